#!/usr/bin/env python3
"""Writes the golden-test inputs under this folder: realistic device output with computed
checksums. Independent of the Rust code on purpose (the NodeFrame2 bytes are laid out here
from the protocol table, not by `nodeframe::encode`), so the golden test checks the parsers
against a second reading of each format.

Run from this folder: python3 make_samples.py (it is deterministic: fixed seed).
The expected transcripts (*.snap, insta snapshots) are written by the Rust test
(`cargo insta review`, or INSTA_UPDATE=always) and reviewed by hand.
"""

import math
import random
import struct
from functools import reduce

random.seed(7)


def nmea(body):
    """`$body*hh` with the XOR checksum of the bytes between `$` and `*`."""
    body = body.lstrip("$")
    return "$%s*%02X" % (body, reduce(lambda a, c: a ^ ord(c), body, 0))


# --- DWM1001 `lec`: a tag on a work vehicle passing four cone anchors of a lane closure ---
ANCHORS = [(0x1C8A, 0.00, 0.00, 0.70), (0x5B21, 10.00, 0.00, 0.70), (0x9E04, 20.00, 0.00, 0.70),
           (0xD3F7, 20.00, 3.50, 0.70)]


def lec_line(tag, anchors, pos=True, hex_prefix=False):
    fields = ["DIST", str(len(anchors))]
    for k, (aid, x, y, z) in enumerate(anchors):
        d = math.dist(tag, (x, y, z)) + random.gauss(0.0, 0.03)
        ident = ("0x%04X" if hex_prefix else "%04X") % aid
        fields += ["AN%d" % k, ident, "%.2f" % x, "%.2f" % y, "%.2f" % z, "%.2f" % d]
    if pos:
        fields += ["POS"] + ["%.2f" % (c + random.gauss(0.0, 0.05)) for c in tag] + [str(random.randint(60, 95))]
    return ",".join(fields)


lec = ["dwm> lec"]
for i in range(6):
    lec.append(lec_line((2.0 + 1.5 * i, 1.75, 1.20), ANCHORS))
lec.append(lec_line((11.0, 1.75, 1.20), ANCHORS[:2], pos=False))
lec.append(lec_line((11.5, 1.75, 1.20), ANCHORS, hex_prefix=True))
# The interleaved output the firmware produces at high update rates.
good = lec_line((12.0, 1.75, 1.20), ANCHORS).split(",")
lec.append(",".join(good[:22] + good[20:]))
# A line cut by a buffer overrun: the rest of it is lost.
lec.append(lec_line((12.5, 1.75, 1.20), ANCHORS)[:61])
lec.append(lec_line((13.0, 1.75, 1.20), ANCHORS[:3]))
with open("dwm1001_lec.txt", "w", newline="") as f:
    f.write("".join(line + "\r\n" for line in lec) + "\r\n")

# Lines that break one rule each: the rejections the service must log and skip.
lec_bad = [
    "DIST,3,AN0,1C8A,0.00,0.00,0.70,2.31,AN1,5B21,10.00,0.00,0.70,8.12",  # count 3, two blocks
    "DIST,1,AN0,1C8A,0.00,0.00,0.70,2.31,AN1,5B21,10.00,0.00,0.70,8.12",  # count 1, two blocks
    "DIST,2,AN0,1C8A,0.00,0.00,0.70,-0.04,AN1,5B21,10.00,0.00,0.70,8.12",  # negative range
    "DIST,2,AN0,1C8A,0.00,0.00,0.70,nan,AN1,5B21,10.00,0.00,0.70,8.12",  # NaN range
    "DIST,2,AN0,1C8A,0.00,0.00,0.70,inf,AN1,5B21,10.00,0.00,0.70,8.12",  # infinite range
    "DIST,2,AN0,1C8A,0.00,0.00,0.70,2.31,AN1,15B21,10.00,0.00,0.70,8.12",  # id over 16 bits
    "DIST,2,AN0,1C8A,0.00,0.00,0.70,2.31,AN2,5B21,10.00,0.00,0.70,8.12",  # label out of order
    "DIST,2,AN0,1C8A,0.00,0.00,0.70,2.31,AN1,5B21,10.00,0.00,0.70,8.12,POS,4.10,1.80,1.2,140",  # quality > 100
    "DIST,two,AN0,1C8A,0.00,0.00,0.70,2.31",  # count not a number
    "POS,4.10,1.80,1.22,81",  # lep output, not lec
]
with open("dwm1001_lec_bad.txt", "w", newline="") as f:
    f.write("".join(line + "\r\n" for line in lec_bad))

# --- NMEA 0183 from a dual-antenna RTK/INS receiver (u-blox style, NMEA 4.1, 1 Hz) ---
nm = [
    nmea("GNGGA,101527.00,,,,,0,00,99.99,,,,,,"),  # before the first fix
    nmea("GNRMC,101527.00,V,,,,,,,140525,,,N,V"),
    nmea("GNTXT,01,01,02,u-blox AG - www.u-blox.com"),
]
lat0, lon0 = 48 + 8.10602 / 60, 11 + 34.92012 / 60
for i in range(5):
    t = "1015%02d.00" % (28 + i)
    lat = lat0 + i * 2.0e-6
    lon = lon0 + i * 2.7e-5
    lat_s = "%02d%011.8f" % (int(lat), (lat - int(lat)) * 60)
    lon_s = "%03d%011.8f" % (int(lon), (lon - int(lon)) * 60)
    quality = 5 if i == 0 else 4
    nm.append(nmea("GNGGA,%s,%s,N,%s,E,%d,%d,0.%02d,519.%03d,M,47.416,M,1.0,0123"
                   % (t, lat_s, lon_s, quality, 24 + i % 3, 52 + i, 512 + 7 * i)))
    nm.append(nmea("GNRMC,%s,A,%s,N,%s,E,%.3f,%.2f,140525,,,%s,V"
                   % (t, lat_s, lon_s, 4.10 + 0.05 * i, 83.74 + 0.03 * i, "F" if i == 0 else "R")))
    nm.append(nmea("GNHDT,%.3f,T" % (83.902 + 0.021 * i)))
    if i == 1:
        nm.append(nmea("GNVTG,83.77,T,,M,4.150,N,7.686,K,R"))
        nm.append(nmea("GNGSA,A,3,02,05,13,15,18,20,23,24,29,,,,0.98,0.53,0.82,1"))
    if i == 2:
        # A sentence cut by the next one (bytes lost on the line), and a bit error.
        nm.append(nmea("GNGGA,101530.00,4808.1060,N,01134.9")[:30] + nm[-3])
        corrupted = nmea("GNHDT,83.944,T")
        nm.append(corrupted.replace("83.944", "83.954"))
    if i == 3:
        nm.append(nmea("GNZDA,101531.00,14,05,2025,00,00"))
        nm.append(nmea("GPGGA,101531.00,4808.1060,N,01134.9210,E,1,08,1.1,520.1,M,47.4,M,,"))  # GPS-only, no DGPS
        nm.append(nmea("INHDT,359.996,T"))
        nm.append("$GNHDT,84.000,T")  # no checksum
with open("nmea.txt", "w", newline="") as f:
    f.write("".join(line + "\r\n" for line in nm))

# --- LinkTrack NodeFrame2: a tag ranging to four anchors, laid out from the protocol table ---


def int24(v):
    assert -(1 << 23) <= v < (1 << 23)
    return struct.pack("<i", v)[:3]


def frame(tag_id, system_time, nodes, pos_mm=(4100, 1800, 1200), vel=(41000, 120, -30), voltage_mv=4921,
          local_time=None):
    body = bytearray()
    body += bytes([0x55, 0x04]) + b"\0\0"
    body += bytes([2, tag_id])                       # role tag, id
    body += struct.pack("<I", system_time)
    body += bytes([5, 6, 12])                        # eop, cm
    for v in pos_mm:
        body += int24(v)
    for v in vel:
        body += int24(v)
    body += bytes(9)
    body += struct.pack("<3f", 0.0125, -0.0031, 0.0507)    # gyro
    body += struct.pack("<3f", 0.312, -0.044, 9.806)       # accelerometer
    body += bytes(12)
    body += struct.pack("<3h", 120, -45, 8390)             # angles, 0.01 deg
    body += struct.pack("<4f", 0.7431, 0.0049, -0.0038, 0.6691)
    body += bytes(4)
    body += struct.pack("<I", system_time - 17 if local_time is None else local_time)
    body += bytes(10)
    body += struct.pack("<H", voltage_mv)
    body += bytes([len(nodes)])
    assert len(body) == 119
    for role, nid, dis_mm, fp, rx, t in nodes:
        body += bytes([role, nid]) + int24(dis_mm) + bytes([fp, rx]) + struct.pack("<I", t) + bytes(2)
    length = len(body) + 1
    body[2:4] = struct.pack("<H", length)
    body.append(sum(body) % 256)
    return bytes(body)


def anchors(t, ds):
    return [(1, k, d, 168 + k, 161 + k, t - 3) for k, d in enumerate(ds)]


stream = []
a = frame(0, 1_204_331, anchors(1_204_331, [2312, 8105, 18042, 18343]))
b = frame(0, 1_204_431, anchors(1_204_431, [2790, 7650, 17590, 17912]))
c = frame(0, 1_204_531, anchors(1_204_531, [3274, 7199, 17140, 17481]))
d = frame(0, 1_204_631, anchors(1_204_631, [3760, 6748, 16691, 17052]))
e = frame(0, 1_204_731, anchors(1_204_731, [4251, 6300, 16243, 16625])[:3])
f0 = frame(0, 1_204_831, [])
neg = frame(0, 1_204_931, anchors(1_204_931, [4745, -12, 15797]))
g = frame(0, 1_205_031, anchors(1_205_031, [5240, 5410, 15350, 15772]))
bad_sum = bytearray(c)
bad_sum[-1] ^= 0x5A
stream.append(("tail of a frame sent before the port was opened", a[-40:]))
stream.append(("frame: 4 anchors", a))
stream.append(("frame: 4 anchors", b))
stream.append(("the same frame as the next one with its checksum byte corrupted", bytes(bad_sum)))
stream.append(("frame: 4 anchors", c))
stream.append(("line noise with a false header 55 04 declaring 133 bytes", bytes([0x00, 0xFF, 0x55, 0x04, 0x85, 0x00, 0x13, 0x37])))
stream.append(("frame: 4 anchors", d))
stream.append(("the first 70 bytes of a frame, cut short by the next one", e[:70]))
stream.append(("frame: 3 anchors", e))
stream.append(("frame: no nodes", f0))
stream.append(("frame with a negative distance (-12 mm) in node 1", neg))
stream.append(("header with an impossible length (200)", bytes([0x55, 0x04, 200, 0])))
stream.append(("frame: 4 anchors", g))
stream.append(("the first 50 bytes of a frame: the recording ends there", g[:50]))

with open("nodeframe2.hex", "w") as out:
    out.write("# LinkTrack NodeFrame2 byte stream, hex; '#' starts a comment. Written by make_samples.py.\n")
    for comment, data in stream:
        out.write("# %s (%d bytes)\n" % (comment, len(data)))
        for i in range(0, len(data), 32):
            out.write(" ".join("%02x" % x for x in data[i:i + 32]) + "\n")

# --- plain CSV ---
csv_lines = [
    "anchor_id,range_m",
    "# recorded 2025-05-14 10:15, lane closure A9 km 512",
    "7306,2.31",
    "23329,8.12",
    "40452, 18.04  # far cone",
    "54263,18.35",
    "",
    "7306,2.79",
    "7306,-0.02",
    "23329,NaN",
    "4294967296,1.00",
    "40452",
    "54263,17.91,extra",
]
with open("ranges.csv", "w", newline="") as f:
    f.write("".join(line + "\n" for line in csv_lines))
