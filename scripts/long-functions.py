#!/usr/bin/env python3
"""Functions longer than a limit (default 120 lines, signature to closing brace) in the Rust files
git tracks, except the two whose length is their job: the pickle interpreter's opcode loop and
the HDF5 label locator. Exits 1 when there is one. .ci/run runs it.

    scripts/long-functions.py [LIMIT]
"""
import re
import subprocess
import sys

ALLOWED = {("ipl-data/src/pickle.rs", "run"), ("ipl-data/src/labels.rs", "locate_labels")}
START = re.compile(r"^(\s*)(?:pub(?:\([a-z]+\))? )?(?:const )?(?:async )?(?:unsafe )?fn (\w+)")


def long_functions(path, limit):
    """(name, first line, length) of each function of `path` over `limit` lines."""
    with open(path, encoding="utf-8") as f:
        lines = f.read().split("\n")
    found = []
    for i, line in enumerate(lines):
        m = START.match(line)
        if not m:
            continue
        indent, j = len(m.group(1)), i
        while j < len(lines) and not lines[j].rstrip().endswith(("{", ";")):
            j += 1
        if j == len(lines) or lines[j].rstrip().endswith(";"):
            continue  # a declaration without a body
        close = " " * indent + "}"
        k = j + 1
        while k < len(lines) and not (lines[k].startswith(close) and lines[k][indent] == "}"):
            k += 1
        if k - i + 1 > limit:
            found.append((m.group(2), i + 1, k - i + 1))
    return found


def main():
    limit = int(sys.argv[1]) if len(sys.argv) > 1 else 120
    files = subprocess.check_output(["git", "ls-files", "*.rs"], text=True).split()
    over = [
        (path, name, line, length)
        for path in files
        for name, line, length in long_functions(path, limit)
        if (path, name) not in ALLOWED
    ]
    for path, name, line, length in over:
        print(f"{path}:{line}: fn {name} is {length} lines (limit {limit})")
    print(f"{len(over)} function(s) over {limit} lines outside the allowed two")
    return 1 if over else 0


if __name__ == "__main__":
    sys.exit(main())
