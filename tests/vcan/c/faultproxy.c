/* Bus-level fault injector for the vcan tests: forwards frames from IN to OUT (only 29-bit frames
 * whose J1939 source address is SA, so that two proxies in opposite directions do not loop), and
 * injects faults with given probabilities, deterministically from a seed. Every injected fault is
 * written as one line to the fault log (ground truth for "every fault is counted"):
 *   <secs.usecs> <kind> <ID>#<DATA as sent or dropped>
 *
 * usage: faultproxy IN OUT SA_HEX [--drop P] [--burst N] [--dup P] [--flip P] [--dlc P]
 *                   [--delay P:MS] [--only ID_HEX] [--seed S] [--log FILE] [--after S] [--for S]
 *   --drop P     drop a frame with probability P (0..1); --burst N: each drop loses N frames
 *   --dup P      send a frame twice (a repeated counter)
 *   --flip P     flip one random bit in bytes 0..6 (a bad checksum for counter/checksum frames)
 *   --dlc P      send the frame with DLC 7 instead of 8
 *   --delay P:MS hold a frame back MS ms (later frames overtake it: reordering)
 *   --only ID    inject faults only into frames with this 29-bit id (others pass unchanged)
 *   --after S / --for S   inject only from S seconds after start, for S seconds
 * SIGTERM/SIGINT: print counts to stderr and exit 0. */
#include "cansock.h"
#include <errno.h>
#include <poll.h>
#include <stdint.h>
#include <time.h>
#include <unistd.h>

static uint64_t rng_state;
static double uniform(void) { /* xorshift64* */
  rng_state ^= rng_state >> 12; rng_state ^= rng_state << 25; rng_state ^= rng_state >> 27;
  return (double)((rng_state * 2685821657736338717ULL) >> 11) / 9007199254740992.0;
}

static double now_s(void) {
  struct timespec ts; clock_gettime(CLOCK_REALTIME, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}
static double mono_s(void) {
  struct timespec ts; clock_gettime(CLOCK_MONOTONIC, &ts);
  return ts.tv_sec + ts.tv_nsec * 1e-9;
}

static FILE *flog;
static void log_fault(const char *kind, const struct can_frame *f) {
  if (!flog) return;
  fprintf(flog, "%.6f %s %08X#", now_s(), kind, f->can_id & CAN_EFF_MASK);
  for (int i = 0; i < f->can_dlc; i++) fprintf(flog, "%02X", f->data[i]);
  fputc('\n', flog);
  fflush(flog);
}

#define MAXHELD 64
struct held { struct can_frame f; double due; };

int main(int argc, char **argv) {
  if (argc < 4) { fprintf(stderr, "usage: %s IN OUT SA_HEX [options]\n", argv[0]); return 2; }
  double p_drop = 0, p_dup = 0, p_flip = 0, p_dlc = 0, p_delay = 0, delay_ms = 0, after = 0, dur = 1e18;
  int burst = 1; long only = -1; uint64_t seed = 1; const char *logpath = NULL;
  for (int i = 4; i < argc; i++) {
    const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
    if (!v) { fprintf(stderr, "%s needs a value\n", a); return 2; }
    if (!strcmp(a, "--drop")) p_drop = atof(v);
    else if (!strcmp(a, "--burst")) burst = atoi(v);
    else if (!strcmp(a, "--dup")) p_dup = atof(v);
    else if (!strcmp(a, "--flip")) p_flip = atof(v);
    else if (!strcmp(a, "--dlc")) p_dlc = atof(v);
    else if (!strcmp(a, "--delay")) { if (sscanf(v, "%lf:%lf", &p_delay, &delay_ms) != 2) { fprintf(stderr, "--delay P:MS\n"); return 2; } }
    else if (!strcmp(a, "--only")) only = strtol(v, NULL, 16);
    else if (!strcmp(a, "--seed")) seed = strtoull(v, NULL, 10);
    else if (!strcmp(a, "--log")) logpath = v;
    else if (!strcmp(a, "--after")) after = atof(v);
    else if (!strcmp(a, "--for")) dur = atof(v);
    else { fprintf(stderr, "unknown option %s\n", a); return 2; }
    i++;
  }
  rng_state = seed * 0x9E3779B97F4A7C15ULL + 1;
  if (logpath && !(flog = fopen(logpath, "w"))) { perror(logpath); return 1; }
  unsigned sa = strtoul(argv[3], NULL, 16) & 0xFF;
  int in = cansock_open(argv[1]), out = cansock_open(argv[2]);
  setsockopt(out, SOL_CAN_RAW, CAN_RAW_FILTER, NULL, 0);
  struct can_filter flt = { .can_id = CAN_EFF_FLAG | sa, .can_mask = CAN_EFF_FLAG | CAN_RTR_FLAG | 0xFF };
  setsockopt(in, SOL_CAN_RAW, CAN_RAW_FILTER, &flt, sizeof flt);
  cansock_stop_on_signals();

  struct held held[MAXHELD]; int nheld = 0, to_drop = 0;
  long forwarded = 0, dropped = 0, dups = 0, flips = 0, dlcs = 0, delays = 0;
  double t0 = mono_s();
  fprintf(stderr, "faultproxy: %s -> %s (SA %02X)\n", argv[1], argv[2], sa);
  while (running) {
    double t = mono_s();
    int timeout = -1;
    for (int k = 0; k < nheld; k++) { /* release due held frames */
      if (held[k].due <= t) {
        if (write(out, &held[k].f, sizeof held[k].f) < 0 && errno != ENOBUFS) { perror("write"); return 1; }
        held[k--] = held[--nheld];
      }
    }
    for (int k = 0; k < nheld; k++) {
      int ms = (int)((held[k].due - t) * 1000) + 1;
      if (timeout < 0 || ms < timeout) timeout = ms;
    }
    struct pollfd pfd = { .fd = in, .events = POLLIN };
    int r = poll(&pfd, 1, timeout);
    if (r < 0) { if (errno == EINTR) continue; perror("poll"); return 1; }
    if (r == 0) continue;
    struct can_frame f;
    if (read(in, &f, sizeof f) != sizeof f) { if (errno == EINTR) continue; perror("read"); return 1; }
    double since = mono_s() - t0;
    int active = since >= after && since < after + dur && (only < 0 || (long)(f.can_id & CAN_EFF_MASK) == only);
    if (active && to_drop == 0 && uniform() < p_drop) to_drop = burst;
    if (active && to_drop > 0) { to_drop--; dropped++; log_fault("drop", &f); continue; }
    if (active && f.can_dlc >= 7 && uniform() < p_flip) {
      int bit = (int)(uniform() * 56); f.data[bit / 8] ^= 1 << (bit % 8); flips++; log_fault("flip", &f);
    }
    if (active && f.can_dlc == 8 && uniform() < p_dlc) { f.can_dlc = 7; dlcs++; log_fault("dlc", &f); }
    if (active && nheld < MAXHELD && uniform() < p_delay) {
      held[nheld].f = f; held[nheld].due = mono_s() + delay_ms / 1000.0; nheld++; delays++;
      log_fault("delay", &f); continue;
    }
    if (write(out, &f, sizeof f) < 0 && errno != ENOBUFS) { perror("write"); return 1; }
    forwarded++;
    if (active && uniform() < p_dup) {
      if (write(out, &f, sizeof f) < 0 && errno != ENOBUFS) { perror("write"); return 1; }
      dups++; log_fault("dup", &f);
    }
  }
  fprintf(stderr, "faultproxy: forwarded %ld, dropped %ld, duplicated %ld, bit flips %ld, wrong DLC %ld, delayed %ld\n",
          forwarded, dropped, dups, flips, dlcs, delays);
  if (flog) fclose(flog);
  return 0;
}
