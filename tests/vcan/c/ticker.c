/* Platform jitter reference for the soak (tests/vcan/cases/90-soak.sh), in the spirit of cyclictest:
 * the simplest possible 10 ms CAN task. Sends one 8-byte frame (a counter in byte 0..3) every
 * PERIOD_MS on IFACE at absolute deadlines (clock_nanosleep TIMER_ABSTIME); a wake-up later than
 * a whole period skips to the next grid point, as the gateway's tokio interval (Skip) does. Run at
 * the gateway's priority beside it, its inter-arrival times in the capture show what the (emulated)
 * machine itself does to a 10 ms loop; the soak compares the gateway's cycle gaps against them.
 *
 * usage: ticker IFACE ID_HEX PERIOD_MS      (runs until SIGTERM/SIGINT)
 * On exit prints `ticker: sent N frames, skipped K periods, worst wake-up lateness L ms`. */
#include "cansock.h"
#include <stdint.h>
#include <time.h>
#include <unistd.h>

static int64_t ns_of(const struct timespec *t) { return (int64_t)t->tv_sec * 1000000000LL + t->tv_nsec; }

int main(int argc, char **argv) {
  if (argc < 4) { fprintf(stderr, "usage: %s IFACE ID_HEX PERIOD_MS\n", argv[0]); return 2; }
  uint32_t id = (uint32_t)strtoul(argv[2], NULL, 16);
  double period_ms = atof(argv[3]);
  if (!(period_ms > 0)) { fprintf(stderr, "ticker: PERIOD_MS must be > 0\n"); return 2; }
  int s = cansock_open(argv[1]);
  cansock_tx_only(s);
  cansock_stop_on_signals();

  const int64_t period = (int64_t)(period_ms * 1e6);
  struct timespec t0; clock_gettime(CLOCK_MONOTONIC, &t0);
  int64_t next = ns_of(&t0) + period, worst = 0;
  uint64_t sent = 0, skipped = 0;
  struct can_frame f; memset(&f, 0, sizeof f);
  f.can_id = (id & CAN_EFF_MASK) | CAN_EFF_FLAG; f.can_dlc = 8;
  while (running) {
    struct timespec dl = { (time_t)(next / 1000000000LL), (long)(next % 1000000000LL) };
    if (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &dl, NULL) != 0) continue; /* signal */
    struct timespec now; clock_gettime(CLOCK_MONOTONIC, &now);
    int64_t late = ns_of(&now) - next;
    if (late > worst) worst = late;
    memcpy(f.data, &sent, 4);
    if (write(s, &f, sizeof f) == (ssize_t)sizeof f) sent++;
    next += period;
    while (next <= ns_of(&now)) { next += period; skipped++; } /* Skip, as tokio's interval */
  }
  printf("ticker: sent %llu frames, skipped %llu periods, worst wake-up lateness %.3f ms\n",
         (unsigned long long)sent, (unsigned long long)skipped, worst / 1e6);
  return 0;
}
