#!/usr/bin/env python3
"""The module import graph of each crate, from its `crate::…` and `super::…` paths (grouped
`use` lists included; comments and `#[cfg(test)]` modules left out), and the circles in it.

    scripts/import-cycles.py src ipl-core/src ipl-algos/src ipl-envs/src ipl-data/src

Exits 1 when a crate has a circle (a module importing one that imports it back, directly or
through others): the layering that README.md's architecture section draws. .ci/run runs it.
"""
import os
import re
import sys


def modules(root):
    """Module path (`experiment::run`) -> source text, for every .rs file below `root`."""
    found = {}
    for folder, _, files in os.walk(root):
        for name in files:
            if name.endswith(".rs"):
                path = os.path.join(folder, name)
                parts = os.path.relpath(path, root)[:-3].split(os.sep)
                if parts[-1] in ("mod", "lib", "main"):
                    parts = parts[:-1]
                with open(path, encoding="utf-8") as f:
                    found["::".join(parts)] = f.read()
    return found


def code(text):
    """The text without its test module and comments."""
    cut = text.find("#[cfg(test)]")
    text = text if cut < 0 else text[:cut]
    return re.sub(r"//[^\n]*", "", text)


def group_items(text, start):
    """The top-level items of the `{…}` group opening at `start`."""
    depth, item_start, items = 0, start + 1, []
    for k in range(start, len(text)):
        c = text[k]
        if c == "{":
            depth += 1
        elif c == "}":
            depth -= 1
            if depth == 0:
                items.append(text[item_start:k])
                return items
        elif c == "," and depth == 1:
            items.append(text[item_start:k])
            item_start = k + 1
    return items


def paths_at(text, start, prefix):
    """The module paths a path expression starting at `start` names (expanding `{…}`)."""
    if text.startswith("{", start):
        out = []
        for item in group_items(text, start):
            item = item.strip()
            if item:
                out += paths_at(item, 0, prefix)
        return out
    m = re.match(r"(\w+(?:::\w+)*)", text[start:])
    if not m:
        return []
    segments = prefix + m.group(1).split("::")
    after = start + len(m.group(1))
    if text.startswith("::{", after):
        return paths_at(text, after + 2, segments)
    return [segments]


def edges(mods):
    """Module -> the other modules of the crate it names."""
    graph = {m: set() for m in mods}
    for module, text in mods.items():
        text = code(text)
        parent = module.split("::")[:-1]
        for m in re.finditer(r"\b(crate|super)::", text):
            for segments in paths_at(text, m.end(), parent if m.group(1) == "super" else []):
                for k in range(len(segments), 0, -1):
                    target = "::".join(segments[:k])
                    nested = module.startswith(target + "::") or target.startswith(module + "::")
                    if target in mods and target != module and not nested:
                        graph[module].add(target)
                        break
    return graph


def circles(graph):
    """The strongly connected components of more than one module (Tarjan)."""
    index, low, stack, on_stack, found = {}, {}, [], set(), []

    def visit(v):
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in graph:
        if v not in index:
            visit(v)
    return found


def main():
    status = 0
    for root in sys.argv[1:]:
        graph = edges(modules(root))
        found = circles(graph)
        count = sum(len(v) for v in graph.values())
        print(f"{root}: {count} import edges, circles: {found or 'none'}")
        status |= bool(found)
    return status


if __name__ == "__main__":
    sys.exit(main())
