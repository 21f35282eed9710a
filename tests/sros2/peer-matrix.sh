#!/usr/bin/env bash
# Runs the peer-vs-peer matrix of README.md: every case in its own private network
# namespace (loopback only, no DDS traffic can leave the machine), with a packet capture that
# is searched for the cleartext marker and summarised (encapsulation of the DATA payloads).
#
# Usage: tests/sros2/peer-matrix.sh KEYSTORE ROGUE_KEYSTORE [LOGDIR]
#   KEYSTORE, ROGUE_KEYSTORE: SROS2 keystores with enclaves /feeder and /listener, the rogue
#   one made with another CA (e.g. `ros2 security create_keystore` + `create_enclave`).
#   LOGDIR (default target/sros2-peers/matrix): per case *.writer.log *.reader.log *.pcap.
# Env: SECS (writer run time, default 4), READ_SECS (reader run time, default 9).
# Needs root (unshare -n), tcpdump optional. Prints one line per case and exits 1 when a case
# did not give what it expects (only cases with expect ok|none count; "?" = measured only).
set -euo pipefail
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
REPO=$(cd "$HERE/../.." && pwd)
[ $# -ge 2 ] || { echo "usage: $0 KEYSTORE ROGUE_KEYSTORE [LOGDIR]" >&2; exit 2; }
KS=$(realpath "$1"); RKS=$(realpath "$2")
LOGS=$(realpath -m "${3:-$REPO/target/sros2-peers/matrix}")
SECS=${SECS:-4}; READ_SECS=${READ_SECS:-9}
MARKER=TACTILE-PLAINTEXT-MARKER
"$HERE/build-peers.sh"
B=$REPO/target/sros2-peers/bin
mkdir -p "$LOGS"
have_tcpdump=0; command -v tcpdump >/dev/null && have_tcpdump=1
FEEDER=$KS/enclaves/feeder; LISTENER=$KS/enclaves/listener; ROGUE=$RKS/enclaves/listener
fails=0

# case NAME EXPECT(ok|none|?) WRITER_CMD READER_CMD
case_() {
  local name=$1 expect=$2 wcmd=$3 rcmd=$4 pcap=$LOGS/$1.pcap
  rm -f "$pcap"
  local cap=":"
  [ $have_tcpdump = 1 ] && cap="tcpdump -i lo -U -w '$pcap' udp 2>/dev/null & TP=\$!; sleep 0.5"
  unshare -n bash -c "ip link set lo up; ip link set lo multicast on; ip route add 224.0.0.0/4 dev lo
    $cap
    $wcmd > '$LOGS/$name.writer.log' 2>&1 & WP=\$!
    sleep 0.3
    $rcmd > '$LOGS/$name.reader.log' 2>&1; echo reader_rc=\$? >> '$LOGS/$name.reader.log'
    wait \$WP; echo writer_rc=\$? >> '$LOGS/$name.writer.log'
    [ -n \"\${TP:-}\" ] && { sleep 0.3; kill \$TP; wait \$TP; } ; true"
  local rc got marker=? encaps=
  rc=$(sed -n 's/^reader_rc=//p' "$LOGS/$name.reader.log")
  got=$(grep -o 'received .*' "$LOGS/$name.reader.log" | head -1 | cut -c10- | cut -d' ' -f1-2 || true)
  if [ -s "$pcap" ]; then
    marker=$(python3 "$HERE/rtps_payloads.py" "$pcap" "$MARKER" | sed -n 's/^marker_packets=//p')
    encaps=$(python3 "$HERE/rtps_payloads.py" "$pcap" | { grep -o 'encapsulation [0-9a-fx ]*' || true; } |
      cut -d' ' -f2- | tr ' ' '\n' | sed 's/x[0-9]*$//' | sort -u | tr '\n' ' ')
  fi
  local verdict=PASS
  case $expect in
    ok) [ "$rc" = 0 ] || verdict=FAIL ;;
    none) [ "$rc" = 1 ] || verdict=FAIL ;;
    *) verdict=INFO ;;
  esac
  [ $verdict = FAIL ] && fails=$((fails + 1))
  printf '%-4s %-34s expect=%-4s reader_rc=%s %-22s cleartext_marker_pkts=%s data_encaps=%s\n' \
    $verdict "$name" "$expect" "$rc" "$got" "$marker" "${encaps:-none}"
}
cy() { echo "$B/peer_cyclone $*"; }
fa() { echo "$B/peer_fastdds $*"; }

echo "# writer runs $SECS s (after at most 10 s waiting for a match), reader $READ_SECS s; logs in $LOGS"
case_ plain_cy_feed__cy_inputs    ok   "$(cy feed $SECS)" "$(cy listen-inputs $READ_SECS)"
case_ plain_fa_feed__fa_inputs    ok   "$(fa feed $SECS)" "$(fa listen-inputs $READ_SECS)"
case_ plain_cy_feed__fa_inputs    ok   "$(cy feed $SECS)" "$(fa listen-inputs $READ_SECS)"
case_ plain_fa_feed__cy_inputs    ok   "$(fa feed $SECS)" "$(cy listen-inputs $READ_SECS)"
case_ plain_cy_infer__fa_listen   ok   "$(cy feed-inference $SECS)" "$(fa listen $READ_SECS)"
case_ plain_fa_infer__cy_listen   ok   "$(fa feed-inference $SECS)" "$(cy listen $READ_SECS)"
case_ sec_cy_feed__cy_inputs      ok   "$(cy feed $SECS "$FEEDER")" "$(cy listen-inputs $READ_SECS "$LISTENER")"
case_ sec_fa_feed__fa_inputs      ok   "$(fa feed $SECS "$FEEDER")" "$(fa listen-inputs $READ_SECS "$LISTENER")"
case_ sec_cy_feed__fa_inputs      '?'  "$(cy feed $SECS "$FEEDER")" "$(fa listen-inputs $READ_SECS "$LISTENER")"
case_ sec_fa_feed__cy_inputs      '?'  "$(fa feed $SECS "$FEEDER")" "$(cy listen-inputs $READ_SECS "$LISTENER")"
case_ sec_cy_infer__cy_listen     ok   "$(cy feed-inference $SECS "$FEEDER")" "$(cy listen $READ_SECS "$LISTENER")"
case_ sec_fa_infer__fa_listen     ok   "$(fa feed-inference $SECS "$FEEDER")" "$(fa listen $READ_SECS "$LISTENER")"
case_ sec_cy_infer__fa_listen     '?'  "$(cy feed-inference $SECS "$FEEDER")" "$(fa listen $READ_SECS "$LISTENER")"
case_ sec_fa_infer__cy_listen     '?'  "$(fa feed-inference $SECS "$FEEDER")" "$(cy listen $READ_SECS "$LISTENER")"
case_ sec_cy_feed__plain_cy_inputs none "$(cy feed $SECS "$FEEDER")" "$(cy listen-inputs $READ_SECS)"
case_ sec_fa_feed__plain_fa_inputs none "$(fa feed $SECS "$FEEDER")" "$(fa listen-inputs $READ_SECS)"
case_ sec_cy_feed__plain_fa_inputs none "$(cy feed $SECS "$FEEDER")" "$(fa listen-inputs $READ_SECS)"
case_ sec_fa_feed__plain_cy_inputs none "$(fa feed $SECS "$FEEDER")" "$(cy listen-inputs $READ_SECS)"
case_ sec_cy_feed__rogue_cy_inputs none "$(cy feed $SECS "$FEEDER")" "$(cy listen-inputs $READ_SECS "$ROGUE")"
case_ sec_fa_feed__rogue_fa_inputs none "$(fa feed $SECS "$FEEDER")" "$(fa listen-inputs $READ_SECS "$ROGUE")"
echo "# failed cases: $fails"
[ $fails = 0 ]
