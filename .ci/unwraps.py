#!/usr/bin/env python3
"""Counts `.unwrap()` and `.expect(` in the workspace's non-test code.

Non-test code: `crates/*/src/**.rs` except the fuzz crate, items under `#[cfg(test)]`
(and the files of `#[cfg(test)] mod name;`), `tests/`, `benches/` and `examples/`. The count
may only go down: it is checked against `.ci/unwrap-allowance`. Prints each place found.
"""
import os
import re
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PATTERN = re.compile(r"\.unwrap\(\)|\.expect\(")


def strip(line):
    """The line without string literals and comments (close enough for counting)."""
    line = re.sub(r'"(\\.|[^"\\])*"', '""', line)
    return line.split("//")[0]


def item_end(lines, i):
    """The index of the last line of the item starting at line i."""
    depth, opened = 0, False
    for j in range(i, len(lines)):
        s = strip(lines[j])
        for c in s:
            if c == "{":
                depth, opened = depth + 1, True
            elif c == "}":
                depth -= 1
        if opened and depth <= 0:
            return j
        if not opened and s.rstrip().endswith(";"):
            return j
    return len(lines) - 1


def scan(path, test_files):
    lines = open(path, encoding="utf-8").read().split("\n")
    found, i = [], 0
    while i < len(lines):
        if re.match(r"\s*#\[cfg\((all\()?test", lines[i]):
            j = i + 1
            while j < len(lines) and lines[j].strip().startswith("#["):
                j += 1
            m = re.match(r"\s*(pub(\(crate\))? )?mod (\w+);", lines[j]) if j < len(lines) else None
            if m:
                base = os.path.dirname(path)
                stem = os.path.splitext(os.path.basename(path))[0]
                if stem not in ("lib", "main", "mod"):
                    base = os.path.join(base, stem)
                test_files.add(os.path.join(base, m.group(3) + ".rs"))
                test_files.add(os.path.join(base, m.group(3), "mod.rs"))
            i = item_end(lines, j) + 1
            continue
        if PATTERN.search(strip(lines[i])):
            found.append((i + 1, lines[i].strip()))
        i += 1
    return found


def main():
    files = []
    for crate in sorted(os.listdir(os.path.join(ROOT, "crates"))):
        if crate == "tactile-fuzz":
            continue
        src = os.path.join(ROOT, "crates", crate, "src")
        for root, _, names in os.walk(src):
            files += [os.path.join(root, n) for n in sorted(names) if n.endswith(".rs")]
    test_files, found = set(), []
    for path in files:
        for line, text in scan(path, test_files):
            found.append((path, line, text))
    found = [f for f in found if f[0] not in test_files]
    for path, line, text in found:
        print(f"{os.path.relpath(path, ROOT)}:{line}: {text}")
    allowance_file = os.path.join(ROOT, ".ci", "unwrap-allowance")
    allowance = int(open(allowance_file).read().split()[0])
    print(f"unwrap()/expect( outside tests: {len(found)} (allowed: {allowance})")
    if len(found) > allowance:
        print("more than allowed: return an error instead (see docs/style.md)")
        return 1
    if len(found) < allowance:
        print(f"fewer than allowed: lower .ci/unwrap-allowance to {len(found)}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
