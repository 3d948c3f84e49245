/* Bus load generator for the soak (tests/vcan/cases/90-soak.sh): sends 29-bit, 8-byte frames with
 * J1939 PGNs that are not in the dogsync contract (ET1, EFL/P1, LFE, AMB, IC1, VEP1, ... from SA
 * 0x30), pseudo-random data, at an exact average rate. Deadlines come from one start instant
 * (clock_nanosleep TIMER_ABSTIME) and every due frame is sent when the process wakes, so a late
 * wake-up under the VM's emulated CPU becomes a short burst, not a lower rate.
 *
 * usage: loadgen IFACE FRAMES_PER_S [SECONDS]     (runs until SIGTERM/SIGINT without SECONDS)
 * On exit prints `loadgen: sent N frames in S s (R frames/s, target T), K write retries`. */
#include "cansock.h"
#include <errno.h>
#include <poll.h>
#include <stdint.h>
#include <time.h>
#include <unistd.h>

static double mono_s(void) {
  struct timespec ts; clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}

int main(int argc, char **argv) {
  if (argc < 3) { fprintf(stderr, "usage: %s IFACE FRAMES_PER_S [SECONDS]\n", argv[0]); return 2; }
  double rate = atof(argv[2]), secs = argc > 3 ? atof(argv[3]) : 1e18;
  if (!(rate > 0)) { fprintf(stderr, "loadgen: FRAMES_PER_S must be > 0\n"); return 2; }
  int s = cansock_open(argv[1]);
  cansock_tx_only(s);
  cansock_stop_on_signals();

  /* PGNs outside the contract (dbc/vehicle.dbc, dbc/gearbox.dbc): ET1 FEEE, EFL/P1 FEEF, LFE FEF2,
   * AMB FEF5, IC1 FEF6, VEP1 FEF7, LFC FEE9, VW FEEA */
  static const uint32_t pgns[] = { 0xFEEE, 0xFEEF, 0xFEF2, 0xFEF5, 0xFEF6, 0xFEF7, 0xFEE9, 0xFEEA };
  const int npgn = sizeof pgns / sizeof pgns[0];
  uint64_t x = 0x243F6A8885A308D3ULL;
  long sent = 0, retries = 0;
  double t0 = mono_s(), period = 1.0 / rate;
  fprintf(stderr, "loadgen: %s at %.1f frames/s\n", argv[1], rate);
  while (running) {
    double now = mono_s() - t0;
    if (now >= secs) break;
    long due = (long)(now * rate) + 1; /* frames that should have been sent by now */
    while (sent < due && running) {
      struct can_frame f; memset(&f, 0, sizeof f);
      f.can_id = CAN_EFF_FLAG | (6u << 26) | (pgns[sent % npgn] << 8) | 0x30;
      f.can_dlc = 8;
      x ^= x >> 12; x ^= x << 25; x ^= x >> 27;
      uint64_t d = x * 2685821657736338717ULL;
      memcpy(f.data, &d, 8);
      if (write(s, &f, sizeof f) != sizeof f) {
        if (errno == ENOBUFS || errno == EAGAIN || errno == EINTR) {
          retries++;
          struct pollfd p = { .fd = s, .events = POLLOUT };
          poll(&p, 1, 1);
          continue;
        }
        perror("write"); return 1;
      }
      sent++;
    }
    double next = t0 + (double)sent * period; /* due time of the next frame */
    struct timespec ts = { .tv_sec = (time_t)next, .tv_nsec = (long)((next - (time_t)next) * 1e9) };
    clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL);
  }
  double el = mono_s() - t0;
  fprintf(stderr, "loadgen: sent %ld frames in %.3f s (%.1f frames/s, target %.1f), %ld write retries\n",
          sent, el, sent / el, rate, retries);
  return 0;
}
