#!/usr/bin/env python3
"""Fails when a module of a crate uses a module that uses it back.

For every crate under crates/ and every directory module inside one, the modules of that level
are the nodes; an edge a -> b is a path `crate::b…` (at the top level), or `super::b` /
`crate::dir::b` (inside `dir/`), in a's non-test code (`#[cfg(test)]` onwards and test files
left out, comments ignored). A strongly connected set of more than one module is a cycle.
Usage: scripts/module_cycles.py [ROOT]; exit 1 and the cycles printed when there are any.
"""
import glob
import os
import re
import sys


def code(path):
    text = open(path, encoding="utf-8").read()
    cut = text.find("#[cfg(test)]")
    if cut >= 0:
        text = text[:cut]
    return "\n".join(l for l in text.split("\n") if not l.strip().startswith("//"))


def used(text, prefix):
    """Names used right after `prefix` (`crate::`, `super::`), braces of a `use` included."""
    names = set(re.findall(re.escape(prefix) + r"(\w+)", text))
    for m in re.finditer(re.escape(prefix) + r"\{([^}]*)\}", text, re.S):
        for part in m.group(1).split(","):
            part = part.strip()
            if part:
                names.add(re.split(r"::|\s", part)[0])
    return names


def cycles(graph):
    index, low, stack, on, found, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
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
                found.append(sorted(comp))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return found


def level(src, rel_dir):
    """The graph of the modules directly inside `src/rel_dir`."""
    base = os.path.join(src, rel_dir)
    graph = {}
    for f in glob.glob(os.path.join(base, "**", "*.rs"), recursive=True):
        rel = os.path.relpath(f, base)
        first = rel.split(os.sep)[0]
        if rel in ("lib.rs", "main.rs", "mod.rs") or first == "tests" or rel.endswith("tests.rs"):
            continue
        node = first[:-3] if first.endswith(".rs") else first
        text = code(f)
        if rel_dir:
            crate_path = "crate::" + "::".join(rel_dir.split(os.sep)) + "::"
            deps = used(text, crate_path)
            # `super::x` from a file directly in this directory names a sibling.
            if os.sep not in rel:
                deps |= used(text, "super::")
        else:
            deps = used(text, "crate::")
        graph.setdefault(node, set()).update(deps)
    names = set(graph)
    return {m: {d for d in ds if d in names and d != m} for m, ds in graph.items()}


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), "..")
    bad = False
    for src in sorted(glob.glob(os.path.join(root, "crates", "*", "src"))):
        crate = os.path.basename(os.path.dirname(src))
        dirs = [""] + sorted(
            os.path.relpath(d, src) for d in glob.glob(os.path.join(src, "**", ""), recursive=True) if d.rstrip("/") != src
        )
        for d in dirs:
            for c in cycles(level(src, d.rstrip("/"))):
                bad = True
                print(f"{crate}/{d or '.'}: modules that use each other: {' ⇄ '.join(c)}")
    if bad:
        sys.exit(1)
    print("no module cycles")


if __name__ == "__main__":
    main()
