#!/usr/bin/env python3
"""Value by value, two trees of JSON reports (e.g. `reproduce --quick` before
and after a change): what differs, grouped by key with the numbers' largest
relative difference. Timings (`*_secs`, `seconds`) and paths that only name
the two output folders are counted apart. Prints Markdown; exit 0.

    scripts/compare-reports.py BEFORE_DIR AFTER_DIR [--title TEXT] > report.md
"""
import argparse
import json
import os
import re
from collections import defaultdict


def flat(o, p=""):
    if isinstance(o, dict):
        for k, v in o.items():
            yield from flat(v, f"{p}/{k}")
    elif isinstance(o, list):
        for i, v in enumerate(o):
            yield from flat(v, f"{p}[{i}]")
    else:
        yield p, o


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before")
    ap.add_argument("after")
    ap.add_argument("--title", default="Reports compared value by value")
    ap.add_argument("--rename", action="append", default=[], metavar="OLD=NEW",
                    help="a path prefix the two runs wrote under other names (BEFORE=AFTER is always one)")
    a = ap.parse_args()
    renames = [(a.before.rstrip("/"), a.after.rstrip("/"))] + [tuple(r.split("=", 1)) for r in a.rename]
    total = same = 0
    timings = paths = 0
    groups = defaultdict(lambda: [0, 0.0, None, 0.0])
    missing, added = [], []
    files = 0
    for d, _, fs in sorted(os.walk(a.before)):
        for f in sorted(fs):
            if not f.endswith(".json"):
                continue
            rel = os.path.relpath(os.path.join(d, f), a.before)
            other = os.path.join(a.after, rel)
            if not os.path.exists(other):
                missing.append(rel)
                continue
            files += 1
            x = dict(flat(json.load(open(os.path.join(d, f)))))
            y = dict(flat(json.load(open(other))))
            for k in sorted(set(x) | set(y)):
                total += 1
                if k not in x or k not in y:
                    added.append(f"{rel}:{k}" if k in y else f"{rel}:{k} (gone)")
                    continue
                u, v = x[k], y[k]
                if u == v:
                    same += 1
                    continue
                if re.search(r"(_secs|seconds)$", k):
                    timings += 1
                    continue
                if isinstance(u, str) and isinstance(v, str):
                    for old, new in renames:
                        u = u.replace(old, new)
                    if u == v:
                        paths += 1
                        continue
                generic = re.sub(r"\[\d+\]", "[]", k)
                key = f"{rel}: {generic}"
                g = groups[key]
                g[0] += 1
                if isinstance(u, (int, float)) and isinstance(v, (int, float)) and not isinstance(u, bool):
                    g[1] = max(g[1], abs(u - v) / max(abs(u), abs(v), 1e-300))
                    g[3] = max(g[3], abs(u - v))
                else:
                    g[2] = (str(u)[:50], str(v)[:50])
    print(f"# {a.title}\n")
    print(f"`scripts/compare-reports.py {a.before} {a.after}`: {files} JSON files, {total} values.\n")
    print(f"- identical: {same}")
    print(f"- timings that differ: {timings}")
    print(f"- paths that differ only by the output folders: {paths}")
    print(f"- other values that differ: {sum(g[0] for g in groups.values())}, in {len(groups)} keys")
    print(f"- files only before: {len(missing)}; values only on one side: {len(added)}\n")
    if groups:
        print("| key | values | largest relative difference | largest difference |")
        print("|---|---|---|---|")
        for key, (n, rel, text, absolute) in sorted(groups.items()):
            what = f"`{text[0]}` / `{text[1]}` | " if text else f"{rel:.2e} | {absolute:.2e}"
            print(f"| `{key}` | {n} | {what} |")
    for line in missing + added:
        print(f"- only on one side: `{line}`")


if __name__ == "__main__":
    main()
