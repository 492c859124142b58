#!/usr/bin/env python3
"""The workspace's crate graph, drawn from `cargo metadata`: every crate of
ours by its layer, and an arrow from a crate to each crate of ours it depends
on (normal dependencies: what its build links). Writes docs/crate-graph.md (a
Mermaid graph and the same as a table); `--check` exits 1 if that file is not
what the workspace says now (tests/tree.rs runs it).

    python3 scripts/crate-graph.py          # write docs/crate-graph.md
    python3 scripts/crate-graph.py --check  # is it current?
"""

import json
import os
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
OUT = os.path.join(ROOT, "docs", "crate-graph.md")

# Each crate's layer (docs/architecture.md): a crate not listed fails the script,
# so that a new crate is placed on purpose.
LAYERS = {
    "platform": ["formats", "ipc-types", "runtime"],
    "algorithms": ["binner", "calibration", "denoisers", "device-parsers", "mapper", "range-filters",
                   "recordings", "wzdx"],
    "simulator": ["sim-feeder"],
    "services": ["binner-service", "denoiser-service", "fleet", "fleet-bridge", "ingest-service",
                 "mapper-service", "visualiser"],
    "product": ["conemap"],
    "tools": ["bench", "conemap-lab", "training"],
}
SKIP = {"workspace-hack"}


def graph():
    meta = json.loads(subprocess.run(
        ["cargo", "metadata", "--format-version", "1", "--no-deps", "--offline"],
        cwd=ROOT, check=True, capture_output=True, text=True).stdout)
    ours = {p["name"] for p in meta["packages"]} - SKIP
    placed = {c for cs in LAYERS.values() for c in cs}
    if ours != placed:
        sys.exit(f"crate-graph.py: place {sorted(ours - placed)} in LAYERS; drop {sorted(placed - ours)}")
    deps = {}
    for p in meta["packages"]:
        if p["name"] in ours:
            deps[p["name"]] = sorted({d["name"] for d in p["dependencies"]
                                      if d["name"] in ours and d["kind"] is None})
    return deps


def render(deps):
    lines = [
        "# The crate graph",
        "",
        "Written by `python3 scripts/crate-graph.py` from `cargo metadata` (normal",
        "dependencies between the workspace's crates; `tests/tree.rs` checks it is",
        "current). The layers and their rules are in [architecture.md](architecture.md).",
        "",
        "```mermaid",
        "flowchart TB",
    ]
    for layer, crates in LAYERS.items():
        lines.append(f"  subgraph {layer}")
        lines.extend(f"    {c.replace('-', '_')}[{c}]" for c in crates)
        lines.append("  end")
    for c in sorted(deps):
        lines.extend(f"  {c.replace('-', '_')} --> {d.replace('-', '_')}" for d in deps[c])
    lines += ["```", "", "| layer | crate | depends on |", "|---|---|---|"]
    for layer, crates in LAYERS.items():
        lines.extend(f"| {layer} | `{c}` | {', '.join(f'`{d}`' for d in deps[c]) or '(none of ours)'} |"
                     for c in crates)
    return "\n".join(lines) + "\n"


def main():
    text = render(graph())
    if "--check" in sys.argv[1:]:
        try:
            with open(OUT) as f:
                current = f.read()
        except FileNotFoundError:
            current = ""
        if current != text:
            sys.exit("docs/crate-graph.md is not the workspace's graph: run python3 scripts/crate-graph.py")
        return
    with open(OUT, "w") as f:
        f.write(text)


if __name__ == "__main__":
    main()
