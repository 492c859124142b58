#!/usr/bin/env python3
"""gpsd's answers for the NMEA captures of its regression corpus (standard library only).

    python3 data/gpsd/derive.py DIR OUT.json [CAPTURE ...]

DIR holds gpsd's `test/daemon/*.log` captures and the `*.log.chk` files gpsd's
regression test compares against (its own JSON output, one object per line).
For each capture named (default: every capture in DIR with an NMEA position
sentence), OUT.json gets gpsd's TPV reports with a fix (mode >= 2): how many,
the UTC times of day (milliseconds) of them all, how many have a track, and
the times of those with a track while moving (speed at least 1 knot, 0.5144 m/s), the epochs a
vehicle's heading can come from.
"""
import json
import os
import re
import sys

MOVING_M_S = 0.5144
POSITION = re.compile(rb"[$][A-Z0-9]{2}(GGA|RMC|GNS),")


def tod_ms(iso):
    hh, mm, ss = iso.split("T")[1].rstrip("Z").split(":")
    return round((int(hh) * 3600 + int(mm) * 60 + float(ss)) * 1000)


def answers(chk):
    fixes = track = 0
    times = set()
    moving = set()
    with open(chk, encoding="utf-8", errors="replace") as f:
        for line in f:
            if not line.startswith("{"):
                continue
            try:
                tpv = json.loads(line)
            except ValueError:
                continue
            if tpv.get("class") != "TPV" or tpv.get("mode", 0) < 2:
                continue
            fixes += 1
            if "time" in tpv:
                times.add(tod_ms(tpv["time"]))
            if "track" in tpv:
                track += 1
                if tpv.get("speed", 0.0) >= MOVING_M_S and "time" in tpv:
                    moving.add(tod_ms(tpv["time"]))
    return {"fixes": fixes, "fix_tod_ms": sorted(times), "with_track": track, "moving_track_tod_ms": sorted(moving)}


def main():
    src, out = sys.argv[1], sys.argv[2]
    names = sys.argv[3:] or sorted(
        n for n in os.listdir(src)
        if n.endswith(".log") and POSITION.search(open(os.path.join(src, n), "rb").read())
    )
    result = {}
    for n in names:
        chk = os.path.join(src, n + ".chk")
        if os.path.exists(chk):
            result[n] = answers(chk)
    with open(out, "w", encoding="utf-8") as f:
        json.dump(result, f, indent=1, sort_keys=True)
        f.write("\n")
    print(f"{len(result)} captures -> {out}")


if __name__ == "__main__":
    main()
