# The kernel CAN gateway (can-gw) routes vcan0 -> vcan1: a 50-frame burst of contract ids arrives on
# vcan1 complete and in order, and the route's own counter agrees.
. "$REPO/tests/vcan/lib.sh"
cangw -A -s vcan0 -d vcan1 -e || fail "cangw -A failed"
listen candump -L -n 50 -T 60000 vcan1 >out.log
a=$LAST_PID
for n in $(seq 0 49); do
  printf -v d '%02X' $n
  cansend vcan0 0CF00400#${d}7D7D0000000000
done
wait $a || true
[ "$(wc -l <out.log)" = 50 ] || fail "only $(wc -l <out.log) of 50 frames arrived on vcan1"
want=$(for n in $(seq 0 49); do printf '0CF00400#%02X7D7D0000000000\n' $n; done)
got=$(awk '$2=="vcan1"{print $3}' out.log)
[ "$got" = "$want" ] || fail "vcan1 frames differ from what was sent on vcan0"
cangw -L >rules.txt || true   # cangw -L exits non-zero even when it lists rules
cat rules.txt
grep -q -- '-s vcan0 -d vcan1 -e # 50 handled 0 dropped' rules.txt || fail "route counters disagree"
echo "ok: 50 frames routed vcan0 -> vcan1 in order"
