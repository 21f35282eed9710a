#!/usr/bin/env bash
# Installs the Debian packages the tests need and a fresh machine lacks (as root, with apt);
# elsewhere, names what is missing and fails. Called by tests/run.sh.
# - the SROS2 tests (crates/tactile/tests/sros2.rs): Cyclone DDS 0.10 with its security
#   plugins and idlc, Fast DDS 2.9 with fastddsgen (and a Java runtime for it), a C++
#   compiler, openssl (the keystore script), tcpdump (the capture of the wire).
set -euo pipefail
missing=()
need() { # PACKAGE PATH-OR-COMMAND
    if [[ $2 == /* ]]; then [ -e "$2" ] || missing+=("$1"); else command -v "$2" >/dev/null || missing+=("$1"); fi
}
need openssl openssl
need tcpdump tcpdump
need g++ g++
need cyclonedds-tools idlc
need cyclonedds-dev /usr/include/dds/dds.h
need libddsc0debian /usr/lib/x86_64-linux-gnu/libddsc0debian/libdds_security_auth.so
need libfastrtps-dev /usr/include/fastdds/dds/domain/DomainParticipantFactory.hpp
need fastddsgen fastddsgen
# fastddsgen is a Java program whose package does not depend on a Java runtime.
need default-jre-headless java
[ ${#missing[@]} -eq 0 ] && exit 0
if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "== installing Debian packages: ${missing[*]}" >&2
    apt-get update -qq >&2
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >&2
else
    echo "tests/debian-packages.sh: missing Debian packages: ${missing[*]} (apt-get install ${missing[*]})" >&2
    exit 1
fi
