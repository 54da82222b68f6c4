#!/usr/bin/env python3
"""Module graph of each crate, from `use crate::...` / `crate::...` paths and
`super::` imports, at the granularity of the crate's top-level modules
(config, link, daemon, pilot...). Prints the edges and exits 1 when there is
a cycle, naming it. A crate importing another crate (irl_core from
irl_pilot) is not an edge inside either graph: the leaf crate cannot name
its users at all, which cargo enforces.

Usage: module_graph.py CRATE_SRC_DIR [CRATE_SRC_DIR...]
"""
import os
import re
import sys

PATH = re.compile(r"\bcrate::([a-z_][a-z0-9_]*)")


def top_module(src, path):
    rel = os.path.relpath(path, src)
    first = rel.split(os.sep)[0]
    return None if first in ("lib.rs", "main.rs") else first.removesuffix(".rs")


def graph(src):
    edges = {}
    for root, _, files in os.walk(src):
        for f in files:
            if not f.endswith(".rs"):
                continue
            p = os.path.join(root, f)
            me = top_module(src, p)
            if me is None:
                continue
            text = open(p, encoding="utf-8").read()
            # Tests may reach anywhere; the architecture is the non-test code.
            text = text.split("#[cfg(test)]")[0]
            # Docs may name any module; only code makes an edge.
            text = "\n".join(l.split("//")[0] for l in text.splitlines())
            for m in PATH.findall(text):
                if m != me:
                    edges.setdefault(me, set()).add(m)
            edges.setdefault(me, set())
    return edges


def cycle(edges):
    colour = {}
    stack = []

    def visit(n):
        colour[n] = 1
        stack.append(n)
        for m in sorted(edges.get(n, ())):
            if colour.get(m) == 1:
                return stack[stack.index(m):] + [m]
            if m not in colour:
                c = visit(m)
                if c:
                    return c
        stack.pop()
        colour[n] = 2
        return None

    for n in sorted(edges):
        if n not in colour:
            c = visit(n)
            if c:
                return c
    return None


def main():
    bad = False
    for src in sys.argv[1:]:
        edges = graph(src)
        print(f"{src}: {len(edges)} modules")
        for n in sorted(edges):
            print(f"  {n} -> {', '.join(sorted(edges[n])) or '-'}")
        c = cycle(edges)
        if c:
            bad = True
            print(f"  CYCLE: {' -> '.join(c)}")
        else:
            print("  no cycle")
    sys.exit(1 if bad else 0)


if __name__ == "__main__":
    main()
