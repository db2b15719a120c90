#!/usr/bin/env python3
"""Do any two modules of a workspace crate import each other, directly or in a loop?

For each crate (default: every library of the workspace) this runs cargo-modules' dependency graph
(`cargo modules dependencies -p CRATE --lib --no-externs --no-sysroot --no-owns`: the `use` edges between
items, without the structural "owns" edges), folds every item into the module (file) that defines it, and
prints the module cycles it finds (Tarjan's strongly connected components). Exit 0 when there are none.

cargo-modules sees `use` items only, so a parent that calls into a child by path (`curve::draw(..)` in a
`mod.rs` that declares `mod curve;`) while the child imports from its parent (`use super::Record;`) would pass
unseen. The script therefore also reads every file's path expressions (`crate::`, `super::`, `self::` and the
names of the child modules it declares), outside comments and `#[cfg(test)]` modules, and adds those edges:
parent/child loops count as cycles.

    cargo install cargo-modules --version 0.27.0 --locked   # 0.27 is the last for rustc 1.95
    python3 scripts/module_cycles.py [CRATE ...]

cargo-modules files an inherent method under its type's module whatever file holds the `impl`; a `use` through a
re-export (`crate::Scene`) is filed under the defining module.
"""

import collections
import os
import re
import subprocess
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# crate name (as cargo-modules prints it), package, source folder
CRATES = [
    ("interchange", "interchange", "interchange/src"),
    ("scenes", "scenes", "scenes/src"),
    ("sensor_model", "sensor_model", "sensor_model/src"),
    ("sim", "sim", "sim/src"),
    ("detector", "detector", "detector/src"),
    ("learned", "learned", "detector/learned/src"),
    ("lychee_sim", "lychee-sim", "src"),
]


def source_files(crate, src):
    """Each `.rs` file under `src` with the module path it defines: `lib.rs` the crate, `a/b.rs` and
    `a/b/mod.rs` the module `crate::a::b` (as a list of names)."""
    for root, _, files in os.walk(src):
        for f in sorted(files):
            if not f.endswith(".rs"):
                continue
            rel = os.path.relpath(os.path.join(root, f), src)[:-3].split(os.sep)
            if rel[-1] in ("lib", "mod", "main"):
                rel = rel[:-1]
            yield os.path.join(root, f), [crate] + rel


def modules_of_files(crate, src):
    """Every module a file defines."""
    return {"::".join(module) for _, module in source_files(crate, src)}


def defining_module(path, mods, min_names=1):
    """The longest prefix of the item path `path` that is a module of `mods`, trying prefixes of at least
    `min_names` names; None when there is none."""
    parts = path.split("::")
    for i in range(len(parts), min_names - 1, -1):
        prefix = "::".join(parts[:i])
        if prefix in mods:
            return prefix
    return None


def module_edges(dot, mods):
    def module_of(path):
        return defining_module(path, mods) or path.split("::")[0]

    edges = collections.defaultdict(set)
    for m in re.finditer(r'^\s+"([^"]+)" -> "([^"]+)" \[label="uses"', dot, re.M):
        a, b = module_of(m.group(1)), module_of(m.group(2))
        if a != b:
            edges[a].add(b)
    return edges


PATH = re.compile(r"\b((?:crate|super|self|[a-z_][a-z0-9_]*)(?:::[A-Za-z_][A-Za-z0-9_]*)+)")
CHILD = re.compile(r"^\s*(?:pub(?:\([^)]*\))?\s+)?mod\s+([a-z_][a-z0-9_]*)\s*;", re.M)


def path_edges(crate, src, mods, edges):
    """Adds to `edges` the module references written as paths in each file of `src` (see the module doc).
    A path that names only the crate root (a re-export in `lib.rs`) adds no edge."""
    for path, here in source_files(crate, src):
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
        test_mod = re.search(r"^#\[cfg\(test\)\]\s*\n\s*(?:pub(?:\([^)]*\))?\s+)?mod\s+\w+\s*\{", text, re.M)
        if test_mod:
            text = text[: test_mod.start()]
        children = set(CHILD.findall(text))
        for line in text.splitlines():
            code = line.split("//", 1)[0]
            if re.match(r"\s*(pub(\([^)]*\))?\s+)?mod\s", code):
                continue
            for m in PATH.finditer(code):
                parts = m.group(1).split("::")
                head = parts[0]
                if head == "crate":
                    target = [crate] + parts[1:]
                elif head == "super":
                    base = here[:]
                    while parts and parts[0] == "super":
                        base, parts = base[:-1], parts[1:]
                    target = base + parts
                elif head == "self":
                    target = here + parts[1:]
                elif head in children:
                    target = here + parts
                else:
                    continue
                a, b = "::".join(here), defining_module("::".join(target), mods, min_names=2)
                if b and a in mods and a != b:
                    edges[a].add(b)


def cycles(nodes, edges):
    index, low, on, stack, found = {}, {}, set(), [], []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges.get(v, ())):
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

    sys.setrecursionlimit(10000)
    for v in sorted(nodes):
        if v not in index:
            visit(v)
    return found


def main():
    wanted = set(sys.argv[1:])
    total = 0
    for crate, package, src in CRATES:
        if wanted and crate not in wanted and package not in wanted:
            continue
        cmd = ["cargo", "modules", "dependencies", "-p", package, "--lib", "--no-externs", "--no-sysroot",
               "--no-owns"]
        run = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        if run.returncode != 0:
            print(f"{crate}: cargo modules failed: {run.stderr.strip().splitlines()[:1]}", file=sys.stderr)
            return 2
        mods = modules_of_files(crate, os.path.join(ROOT, src))
        edges = module_edges(run.stdout, mods)
        path_edges(crate, os.path.join(ROOT, src), mods, edges)
        found = cycles(mods | set(edges), edges)
        total += len(found)
        print(f"{crate}: {len(mods)} modules, {sum(len(b) for b in edges.values())} module imports, "
              f"{len(found)} cycles")
        for comp in found:
            print("  cycle:", ", ".join(comp))
            for a in comp:
                for b in sorted(edges[a] & set(comp)):
                    print(f"    {a} -> {b}")
    return 1 if total else 0


if __name__ == "__main__":
    sys.exit(main())
