#!/usr/bin/env python3
"""No module cycles: within each crate of the workspace, the top-level
modules (`src/NAME.rs` or `src/NAME/mod.rs`) that name each other through
`crate::NAME` (tests left out) form no cycle. Exits 1 naming each cycle.

    python3 scripts/check-module-cycles.py [--root DIR]
"""
import os
import re
import sys

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")


def crates(root):
    for dirpath, dirnames, filenames in os.walk(root):
        dirnames[:] = [d for d in dirnames if d not in ("target", ".git", "fuzz", ".venv", "runs", "node_modules")]
        if "Cargo.toml" in filenames:
            src = os.path.join(dirpath, "src")
            if os.path.isdir(src):
                yield os.path.relpath(dirpath, root), src


def module_sources(src):
    """Top-level module name -> its text (its own file and its folder's)."""
    mods = {}
    for entry in os.listdir(src):
        path = os.path.join(src, entry)
        if entry.endswith(".rs") and entry not in ("lib.rs", "main.rs"):
            mods.setdefault(entry[:-3], []).append(path)
        elif os.path.isdir(path) and entry != "bin":
            for d, _, fs in os.walk(path):
                mods.setdefault(entry, []).extend(os.path.join(d, f) for f in fs if f.endswith(".rs"))
    texts = {}
    for name, files in mods.items():
        # What the module's code names, not its tests.
        code = (open(f, encoding="utf-8").read().split("#[cfg(test)]")[0] for f in files)
        # Comments (doc links among them) name modules without using them.
        texts[name] = "\n".join(re.sub(r"//.*", "", c) for c in code)
    return texts


def uses(text, names):
    found = set(re.findall(r"\bcrate::(\w+)", text))
    for group in re.findall(r"\buse crate::\{([^}]*)\}", text, re.S):
        found |= set(re.findall(r"(?:^|[,{\s])(\w+)(?=::|\s*[,}]|$)", group))
    return {n for n in found if n in names}


def cycles(graph):
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def main():
    root = sys.argv[sys.argv.index("--root") + 1] if "--root" in sys.argv else ROOT
    failed = 0
    for crate, src in sorted(crates(root)):
        texts = module_sources(src)
        graph = {m: uses(t, texts.keys()) - {m} for m, t in texts.items()}
        for comp in cycles(graph):
            failed += 1
            edges = ", ".join(f"{a} -> {b}" for a in comp for b in sorted(graph[a]) if b in comp)
            print(f"module cycle in {crate}: {' , '.join(comp)} ({edges})", file=sys.stderr)
    if failed == 0:
        print("module cycles: none")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
