/* Minimal SocketCAN read -> write loop: the peer the gateway's frame-in -> frame-out latency is
 * compared with (tests/vcan/cases). Usage: echo IN OUT [ID_HEX]
 * Reads every frame on IN (only ID_HEX, 29-bit, when given) and writes it unchanged to OUT.
 * Blocking read/write on raw sockets, no batching: the lower bound for a user-space forwarder. */
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <unistd.h>

static int open_can(const char *ifname) {
  int s = socket(PF_CAN, SOCK_RAW, CAN_RAW);
  if (s < 0) { perror("socket"); exit(1); }
  struct ifreq ifr;
  memset(&ifr, 0, sizeof ifr);
  strncpy(ifr.ifr_name, ifname, IFNAMSIZ - 1);
  if (ioctl(s, SIOCGIFINDEX, &ifr) < 0) { perror(ifname); exit(1); }
  struct sockaddr_can addr;
  memset(&addr, 0, sizeof addr);
  addr.can_family = AF_CAN;
  addr.can_ifindex = ifr.ifr_ifindex;
  if (bind(s, (struct sockaddr *)&addr, sizeof addr) < 0) { perror("bind"); exit(1); }
  return s;
}

int main(int argc, char **argv) {
  if (argc < 3) { fprintf(stderr, "usage: %s IN OUT [ID_HEX]\n", argv[0]); return 2; }
  int in = open_can(argv[1]);
  int out = open_can(argv[2]);
  /* the output socket receives nothing; the input socket only what we forward */
  setsockopt(out, SOL_CAN_RAW, CAN_RAW_FILTER, NULL, 0);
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
