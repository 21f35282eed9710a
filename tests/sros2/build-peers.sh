#!/usr/bin/env bash
# Builds the two SROS2 test peers (see README.md in this folder):
#   target/sros2-peers/bin/peer_cyclone   (C, Cyclone DDS 0.10 from Debian)
#   target/sros2-peers/bin/peer_fastdds   (C++, Fast DDS 2.9 from Debian)
# Steps: msgs/**.msg --msg2idl.py--> target/sros2-peers/idl/<pkg>.idl
#        --idlc--> target/sros2-peers/cyclone/   --fastddsgen--> target/sros2-peers/fastdds/
#        --gcc/g++--> target/sros2-peers/bin/
# A binary is rebuilt only when one of its inputs (its source, msg2idl.py, this script,
# a .msg file) is newer, so tests can call this every time. One line per step on stderr.
# Usage: tests/sros2/build-peers.sh [--force]    (from any directory)
# Env: NICE (default "nice"; empty to compile at normal priority), CFLAGS, CXXFLAGS.
set -euo pipefail

HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
REPO=$(cd "$HERE/../.." && pwd)
OUT=$REPO/target/sros2-peers
BIN=$OUT/bin
PACKAGES=(xela_server_ros2 sensor_msgs tactile_msgs)  # + their dependencies
NICE=${NICE-nice}
force=0
[ "${1:-}" = --force ] && force=1

log() { echo "build-peers: $*" >&2; }
die() { echo "build-peers: error: $*" >&2; exit 1; }
need_cmd() { # command debian-package
  command -v "$1" >/dev/null 2>&1 || die "$1 not found; install the Debian package $2 (apt-get install $2)"
}
need_file() { # path debian-package what
  [ -e "$1" ] || die "$3 ($1) not found; install the Debian package $2 (apt-get install $2)"
}

# stale TARGET: true when TARGET is missing or older than any of its inputs
stale() {
  local target=$1; shift
  [ "$force" = 1 ] && return 0
  [ -e "$target" ] || return 0
  [ -n "$(find "$REPO/msgs" -name '*.msg' -newer "$target" -print -quit)" ] && return 0
  local f
  for f in "$@"; do [ "$f" -nt "$target" ] && return 0; done
  return 1
}

# Tests call this in parallel: one build at a time, the others then find it up to date.
mkdir -p "$REPO/target"
exec 9>"$OUT.lock"
flock 9

common=("$HERE/msg2idl.py" "$HERE/build-peers.sh")
need_cy=0; need_fa=0
stale "$BIN/peer_cyclone" "$HERE/peer_cyclone.c" "${common[@]}" && need_cy=1
stale "$BIN/peer_fastdds" "$HERE/peer_fastdds.cpp" "${common[@]}" && need_fa=1
if [ $need_cy = 0 ] && [ $need_fa = 0 ]; then
  log "peer_cyclone and peer_fastdds are up to date ($BIN)"
  exit 0
fi

need_cmd python3 python3
if [ $need_cy = 1 ]; then
  need_cmd idlc cyclonedds-tools
  need_cmd gcc gcc
  need_file /usr/include/dds/dds.h cyclonedds-dev "Cyclone DDS headers"
  [ -e /usr/lib/x86_64-linux-gnu/libddsc0debian/libdds_security_auth.so ] ||
    log "warning: Cyclone security plugins not found in /usr/lib/x86_64-linux-gnu/libddsc0debian (Debian package libddsc0debian); secured runs will fail"
fi
if [ $need_fa = 1 ]; then
  need_cmd fastddsgen fastddsgen
  need_cmd g++ g++
  need_file /usr/include/fastdds/dds/domain/DomainParticipant.hpp libfastrtps-dev "Fast DDS headers"
fi

mkdir -p "$OUT/idl" "$BIN"
log "msg2idl: ${PACKAGES[*]} (+ dependencies) from msgs/ -> $OUT/idl"
pkg_args=()
for p in "${PACKAGES[@]}"; do pkg_args+=(--package "$p"); done
list=$(python3 "$HERE/msg2idl.py" "$OUT/idl" "$REPO/msgs" "$REPO/msgs/reference" "${pkg_args[@]}") ||
  die "msg2idl.py failed"
[ -n "$list" ] || die "msg2idl.py wrote no IDL"
mapfile -t idls <<< "$list"

if [ $need_cy = 1 ]; then
  rm -rf "$OUT/cyclone"; mkdir -p "$OUT/cyclone"
  log "idlc: ${#idls[@]} IDL files -> $OUT/cyclone"
  srcs=()
  for f in "${idls[@]}"; do
    idlc -I "$OUT/idl" -o "$OUT/cyclone" "$f" || die "idlc failed on $f"
    srcs+=("$OUT/cyclone/$(basename "${f%.idl}").c")
  done
  log "gcc: peer_cyclone.c -> $BIN/peer_cyclone"
  # shellcheck disable=SC2086
  $NICE gcc ${CFLAGS:--O2 -g -Wall -Wextra} -o "$BIN/peer_cyclone.tmp" "$HERE/peer_cyclone.c" "${srcs[@]}" \
      -I "$OUT/cyclone" -lddsc || die "compiling peer_cyclone failed"
  mv -f "$BIN/peer_cyclone.tmp" "$BIN/peer_cyclone"
fi

if [ $need_fa = 1 ]; then
  rm -rf "$OUT/fastdds"; mkdir -p "$OUT/fastdds"
  # Plain mode on purpose: the IDL already spells pkg::msg::dds_::Name_; -typeros2 would make
  # the registered names pkg::msg::dds_::dds_::Name__.
  log "fastddsgen: ${#idls[@]} IDL files -> $OUT/fastdds"
  $NICE fastddsgen -replace -d "$OUT/fastdds" -I "$OUT/idl" "${idls[@]}" > "$OUT/fastdds/fastddsgen.log" 2>&1 ||
    { cat "$OUT/fastdds/fastddsgen.log" >&2; die "fastddsgen failed"; }
  srcs=()
  for f in "${idls[@]}"; do
    b=$OUT/fastdds/$(basename "${f%.idl}")
    srcs+=("$b.cxx" "${b}PubSubTypes.cxx")
  done
  log "g++: peer_fastdds.cpp -> $BIN/peer_fastdds"
  # shellcheck disable=SC2086
  $NICE g++ ${CXXFLAGS:--O1 -g -std=c++14 -Wall} -o "$BIN/peer_fastdds.tmp" "$HERE/peer_fastdds.cpp" "${srcs[@]}" \
      -I "$OUT/fastdds" -lfastrtps -lfastcdr || die "compiling peer_fastdds failed"
  mv -f "$BIN/peer_fastdds.tmp" "$BIN/peer_fastdds"
fi
log "done: $BIN/peer_cyclone $BIN/peer_fastdds"
