/* Shared by the VM harness's C tools (echo, faultproxy, loadgen, ticker): a raw CAN socket bound to
 * one interface, and SIGTERM/SIGINT clearing `running` so a tool can print its summary and exit. */
#ifndef DOGSYNC_CANSOCK_H
#define DOGSYNC_CANSOCK_H
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>

static volatile sig_atomic_t running __attribute__((unused)) = 1;

static inline void cansock_on_signal(int s) { (void)s; running = 0; }

/* SIGTERM and SIGINT end the tool's loop (`while (running)`) instead of killing it. */
static inline void cansock_stop_on_signals(void) {
  struct sigaction sact;
  memset(&sact, 0, sizeof sact);
  sact.sa_handler = cansock_on_signal;
  sigaction(SIGTERM, &sact, NULL);
  sigaction(SIGINT, &sact, NULL);
}

/* A CAN_RAW socket bound to `ifname`; exits with a message naming what failed. */
static inline int cansock_open(const char *ifname) {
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

/* Transmit only: the socket receives nothing. */
static inline void cansock_tx_only(int s) { setsockopt(s, SOL_CAN_RAW, CAN_RAW_FILTER, NULL, 0); }
#endif
