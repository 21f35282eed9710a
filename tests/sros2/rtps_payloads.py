#!/usr/bin/env python3
"""Summarise the user-data RTPS DATA submessages in a pcap (as tcpdump -w writes it).

Usage: rtps_payloads.py FILE.pcap [MARKER]

Prints one line per (user) writer entity id: the number of DATA submessages and the
encapsulation identifiers of their serialized payloads (0001 = CDR_LE, i.e. XCDR1 plain
little-endian, which RustDDS needs; 0007/0009/0011 would be XCDR2), plus, with MARKER,
the number of UDP packets whose bytes contain MARKER anywhere (cleartext check).
Secured traffic (SRTPS/SEC_* submessages) carries no readable DATA: expect no lines then.
Standard library only.
"""

import struct
import sys
from collections import Counter, defaultdict

DATA = 0x15


def udp_payloads(path):
    with open(path, "rb") as f:
        buf = f.read()
    if len(buf) < 24:
        return
    magic = buf[:4]
    endian = "<" if magic in (b"\xd4\xc3\xb2\xa1", b"\x4d\x3c\xb2\xa1") else ">"
    linktype = struct.unpack(endian + "I", buf[20:24])[0]
    off = 24
    while off + 16 <= len(buf):
        incl = struct.unpack(endian + "I", buf[off + 8:off + 12])[0]
        pkt = buf[off + 16:off + 16 + incl]
        off += 16 + incl
        if linktype == 1:  # Ethernet (tcpdump -i lo)
            if len(pkt) < 14 or pkt[12:14] != b"\x08\x00":
                continue
            ip = pkt[14:]
        elif linktype in (101, 228):  # raw IPv4
            ip = pkt
        elif linktype == 113:  # Linux cooked (tcpdump -i any)
            if pkt[14:16] != b"\x08\x00":
                continue
            ip = pkt[16:]
        else:
            continue
        if len(ip) < 20 or ip[0] >> 4 != 4 or ip[9] != 17:
            continue
        ihl = (ip[0] & 15) * 4
        yield ip[ihl + 8:]


def data_submessages(rtps):
    if len(rtps) < 20 or rtps[:4] != b"RTPS":
        return
    off = 20
    while off + 4 <= len(rtps):
        sid, flags = rtps[off], rtps[off + 1]
        e = "<" if flags & 1 else ">"
        length = struct.unpack(e + "H", rtps[off + 2:off + 4])[0]
        body = rtps[off + 4:off + 4 + length] if length else rtps[off + 4:]
        if sid == DATA and len(body) >= 20:
            to_inline = struct.unpack(e + "H", body[2:4])[0]
            writer = body[8:12]
            p = 4 + to_inline
            if flags & 2:  # inline QoS present: skip the parameter list
                while p + 4 <= len(body):
                    pid, plen = struct.unpack(e + "HH", body[p:p + 4])
                    p += 4 + plen
                    if pid == 1:  # PID_SENTINEL
                        break
            if flags & 4 and p + 2 <= len(body):  # serialized data present
                yield writer, body[p:p + 2]
        if length == 0:
            break
        off += 4 + length


def main():
    if len(sys.argv) not in (2, 3):
        print(__doc__, file=sys.stderr)
        return 2
    marker = sys.argv[2].encode() if len(sys.argv) == 3 else None
    counts = defaultdict(Counter)
    marked = 0
    for udp in udp_payloads(sys.argv[1]):
        if marker and marker in udp:
            marked += 1
        for writer, encaps in data_submessages(udp):
            if writer[3] & 0xC0:  # builtin (SPDP/SEDP/...) writers
                continue
            counts[writer.hex()][encaps.hex()] += 1
    for w, c in sorted(counts.items()):
        print(f"writer {w}: DATA={sum(c.values())} encapsulation " +
              " ".join(f"{k}x{v}" for k, v in sorted(c.items())))
    if marker:
        print(f"marker_packets={marked}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
