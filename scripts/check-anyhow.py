#!/usr/bin/env python3
"""Library crates' public signatures name their errors: `anyhow` belongs in a
binary's `main`, not in what a library gives its callers. Lists every public
function, trait method, field or variant of a library crate (its `src/`, less
`main.rs` and `src/bin/`) whose signature names `anyhow`, and checks the
counts per crate against scripts/anyhow-allowed.txt: a crate may have at
most its listed count (none if unlisted). CI runs it; as signatures are
typed, lower the counts (`--write` rewrites the file to today's counts; it
refuses to raise any).

    python3 scripts/check-anyhow.py           # check
    python3 scripts/check-anyhow.py --list    # every signature found
    python3 scripts/check-anyhow.py --write   # lower the allowed counts to today's
    python3 scripts/check-anyhow.py --root DIR  # check another tree laid out as this one
"""

import os
import re
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
if "--root" in sys.argv[1:]:
    # Another tree laid out as this one (the script's own test).
    ROOT = os.path.abspath(sys.argv[sys.argv.index("--root") + 1])
ALLOWED = os.path.join(ROOT, "scripts", "anyhow-allowed.txt")
# The library crates: (name, source folder).
CRATES = [
    ("formats", "formats/src"), ("ipc-types", "ipc-types/src"), ("runtime", "services/runtime/src"),
    ("binner", "services/binner/src"), ("calibration", "services/calibration/src"),
    ("denoisers", "services/denoisers/src"), ("device-parsers", "services/device-parsers/src"),
    ("mapper", "services/mapper/src"), ("range-filters", "services/range-filters/src"),
    ("recordings", "services/recordings/src"), ("wzdx", "services/wzdx/src"),
    ("sim-feeder", "sim-feeder/src"), ("binner-service", "services/binner-service/src"),
    ("denoiser-service", "services/denoiser-service/src"), ("fleet", "services/fleet/src"),
    ("fleet-bridge", "services/fleet-bridge/src"), ("ingest-service", "services/ingest-service/src"),
    ("mapper-service", "services/mapper-service/src"), ("visualiser", "dashboards/visualiser/src"),
    ("conemap", "services/conemap/src"), ("training", "training/src"), ("bench", "bench/src"),
]

COMMENT = re.compile(r"//[^\n]*|/\*.*?\*/", re.S)
TEST_MODULE = re.compile(r"#\[cfg\(test\)\]\s*mod\s+\w+\s*\{", re.S)


def block_end(text, i):
    """Where the block whose `{` ends just before `i` closes (one past its `}`)."""
    depth = 1
    while i < len(text) and depth:
        depth += {"{": 1, "}": -1}.get(text[i], 0)
        i += 1
    return i


def strip(text):
    """The code without comments and without `#[cfg(test)] mod ... { }` blocks."""
    text = COMMENT.sub("", text)
    while (m := TEST_MODULE.search(text)) is not None:
        text = text[:m.start()] + text[block_end(text, m.end()):]
    return text


def signatures(text):
    """Public signatures naming anyhow: (line, text)."""
    found = []
    # Public functions (free, inherent or in a public trait), up to their body or `;`.
    for m in re.finditer(r"\bpub\s+(?:const\s+|async\s+|unsafe\s+)*fn\s+\w+[^{;]*", text):
        if "anyhow" in m.group(0):
            found.append((text.count("\n", 0, m.start()) + 1, " ".join(m.group(0).split())))
    # Methods of public traits (they have no `pub` of their own).
    for m in re.finditer(r"\bpub\s+trait\s+\w+[^{]*\{", text):
        body = text[m.end():block_end(text, m.end())]
        for f in re.finditer(r"\bfn\s+\w+[^{;]*", body):
            if "anyhow" in f.group(0):
                found.append((text.count("\n", 0, m.end() + f.start()) + 1, " ".join(f.group(0).split())))
    # Public fields and public enums' variants.
    for m in re.finditer(r"\bpub\s+\w+\s*:\s*[^,;{}]*anyhow[^,;{}]*", text):
        found.append((text.count("\n", 0, m.start()) + 1, " ".join(m.group(0).split())))
    for m in re.finditer(r"\bpub\s+enum\s+\w+[^{]*\{", text):
        if "anyhow" in text[m.end():block_end(text, m.end())]:
            found.append((text.count("\n", 0, m.start()) + 1, text[m.start():m.end()].strip()))
    return found


def scan():
    out = {}
    for name, src in CRATES:
        hits = []
        for dirpath, dirnames, files in os.walk(os.path.join(ROOT, src)):
            dirnames[:] = [d for d in dirnames if d != "bin"]
            for f in sorted(files):
                if not f.endswith(".rs") or f == "main.rs":
                    continue
                path = os.path.join(dirpath, f)
                with open(path) as fh:
                    text = strip(fh.read())
                hits += [(os.path.relpath(path, ROOT), line, sig) for line, sig in signatures(text)]
        out[name] = hits
    return out


def read_allowed():
    allowed = {}
    if os.path.exists(ALLOWED):
        with open(ALLOWED) as fh:
            for line in fh:
                line = line.split("#", 1)[0].strip()
                if line:
                    name, count = line.split()
                    allowed[name] = int(count)
    return allowed


def main():
    found = scan()
    if "--list" in sys.argv[1:]:
        for name, hits in found.items():
            for path, line, sig in hits:
                print(f"{name}: {path}:{line}: {sig}")
        return 0
    allowed = read_allowed()
    if "--write" in sys.argv[1:]:
        raised = [n for n, h in found.items() if len(h) > allowed.get(n, 0) and os.path.exists(ALLOWED)]
        if raised:
            print(f"check-anyhow: would raise the allowed count of {raised}: type those errors instead", file=sys.stderr)
            return 1
        with open(ALLOWED, "w") as fh:
            fh.write("# Public signatures naming anyhow that a library crate may still have (scripts/check-anyhow.py).\n"
                     "# Only ever lowered: a crate at 0 is left out.\n")
            for name, hits in found.items():
                if hits:
                    fh.write(f"{name} {len(hits)}\n")
        return 0
    bad = 0
    for name, hits in found.items():
        if len(hits) > allowed.get(name, 0):
            bad += 1
            print(f"check-anyhow: {name} has {len(hits)} public signatures naming anyhow, "
                  f"{allowed.get(name, 0)} allowed:", file=sys.stderr)
            for path, line, sig in hits:
                print(f"  {path}:{line}: {sig}", file=sys.stderr)
    total = sum(len(h) for h in found.values())
    print(f"anyhow in library signatures: {total} in {sum(1 for h in found.values() if h)} crates "
          f"(allowed {sum(allowed.values())})")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
