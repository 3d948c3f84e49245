/* Guest helper of tests/arm64/vm.sh (busybox has neither chrt nor a sub-second clock):
 *   rt fifo PRIO CMD [ARGS...]  exec CMD with SCHED_FIFO priority PRIO (what chrt -f does)
 *   rt now                      print CLOCK_REALTIME in microseconds
 *   rt term PID                 print CLOCK_REALTIME in microseconds, then send SIGTERM to PID
 *                               (the time stamp is taken right before the signal, not a fork earlier) */
#include <sched.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

static long long now_us(void) {
  struct timespec ts;
  clock_gettime(CLOCK_REALTIME, &ts);
  return (long long)ts.tv_sec * 1000000LL + ts.tv_nsec / 1000;
}

int main(int argc, char **argv) {
  if (argc >= 4 && strcmp(argv[1], "fifo") == 0) {
    struct sched_param p = { .sched_priority = atoi(argv[2]) };
    if (sched_setscheduler(0, SCHED_FIFO, &p) != 0) perror("rt: sched_setscheduler");
    execvp(argv[3], argv + 3);
    perror("rt: exec");
    return 127;
  }
  if (argc == 2 && strcmp(argv[1], "now") == 0) { printf("%lld\n", now_us()); return 0; }
  if (argc == 3 && strcmp(argv[1], "term") == 0) {
    long long t = now_us();
    if (kill((pid_t)atoi(argv[2]), SIGTERM) != 0) { perror("rt: kill"); return 1; }
    printf("%lld\n", t);
    return 0;
  }
  fprintf(stderr, "usage: rt fifo PRIO CMD [ARGS...] | rt now | rt term PID\n");
  return 2;
}
