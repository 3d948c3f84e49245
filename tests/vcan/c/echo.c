/* Minimal SocketCAN read -> write loop: the peer the gateway's frame-in -> frame-out latency is
 * compared with (tests/vcan/cases). Usage: echo IN OUT [ID_HEX]
 * Reads every frame on IN (only ID_HEX, 29-bit, when given) and writes it unchanged to OUT.
 * Blocking read/write on raw sockets, no batching: the lower bound for a user-space forwarder. */
#include "cansock.h"
#include <unistd.h>

int main(int argc, char **argv) {
  if (argc < 3) { fprintf(stderr, "usage: %s IN OUT [ID_HEX]\n", argv[0]); return 2; }
  int in = cansock_open(argv[1]);
  int out = cansock_open(argv[2]);
  /* the output socket receives nothing; the input socket only what we forward */
  cansock_tx_only(out);
  if (argc > 3) {
    struct can_filter f = { .can_id = (canid_t)strtoul(argv[3], NULL, 16) | CAN_EFF_FLAG,
                            .can_mask = CAN_EFF_MASK | CAN_EFF_FLAG | CAN_RTR_FLAG };
    setsockopt(in, SOL_CAN_RAW, CAN_RAW_FILTER, &f, sizeof f);
  }
  fprintf(stderr, "echo: forwarding %s -> %s\n", argv[1], argv[2]);
  struct can_frame fr;
  for (;;) {
    ssize_t n = read(in, &fr, sizeof fr);
    if (n != sizeof fr) { perror("read"); return 1; }
    if (write(out, &fr, sizeof fr) != sizeof fr) { perror("write"); return 1; }
  }
}
