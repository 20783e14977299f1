#!/usr/bin/env python3
"""The floors of docs/architecture.md hold in the code.

docs/architecture.md, 'Floors' has a table "| `folder/` | may include |": the one
definition of which top-level folder may use which. This test reads that table and
fails, with one line per problem, when
  1. a source file of a folder includes a header of a folder it may not use
     (`#include "x/..."`; generated protobuf headers `mtmarl/v1/...` count as proto/),
  2. a library or program declared in a folder's CMakeLists.txt (mtmarl_cc_library /
     mtmarl_cc_binary) links a mtmarl_* target declared in a folder it may not use,
  3. two folders (at the second level: worker/data, server/store, ...) include each
     other, directly or through others (a cycle),
  4. a source file outside tests/ and bench/ (and not a *_test.cc) is longer than
     900 lines without saying why in its first 40 lines ("longer than 900 lines
     because ...").
tests/ and bench/ may use every floor; *_test.cc files may use what their folder's
tests need (rules 1 and 3 skip them).

Usage: floors_test.py [SOURCE_DIR] (default: $MTMARL_SOURCE_DIR, else this tree).
Exit 0 when every rule holds, else 1.
"""
import collections
import os
import re
import subprocess
import sys

MAX_LINES = 900
EXEMPT = {"tests", "bench"}
INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"')
ROW = re.compile(r"^\|\s*`([a-z_]+)/`\s*\|\s*(.*?)\s*\|\s*$")


def read_floors(root):
    """{folder: set of folders it may include besides itself} from the docs."""
    path = os.path.join(root, "docs", "architecture.md")
    floors = {}
    in_section = False
    for line in open(path, encoding="utf-8"):
        if line.startswith("## "):
            in_section = line.strip() == "## Floors"
            continue
        m = ROW.match(line) if in_section else None
        if m:
            floors[m.group(1)] = set(re.findall(r"`([a-z_]+)/`", m.group(2)))
    return floors


def source_files(root):
    try:
        out = subprocess.check_output(
            ["git", "-C", root, "ls-files", "--cached", "--others",
             "--exclude-standard", "*.cc", "*.h", "*CMakeLists.txt"],
            text=True, stderr=subprocess.DEVNULL)
        return [f for f in out.split() if os.path.exists(os.path.join(root, f))]
    except (OSError, subprocess.CalledProcessError):
        found = []
        for d, subdirs, names in os.walk(root):
            subdirs[:] = [s for s in subdirs
                          if not s.startswith((".", "build"))]
            for n in names:
                if n.endswith((".cc", ".h")) or n == "CMakeLists.txt":
                    found.append(os.path.relpath(os.path.join(d, n), root))
        return found


def top(path):
    return path.split("/", 1)[0]


def unit(path):
    parts = path.split("/")
    return "/".join(parts[:2]) if len(parts) > 2 else parts[0]


def included_folder(root, target):
    if target.startswith("mtmarl/v1/"):
        return "proto"
    if "/" not in target or not os.path.exists(os.path.join(root, target)):
        return None  # a system or third-party header, or a generated one
    return target


def cycles(edges):
    index, low, stack, on, out = {}, {}, [], set(), []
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
                out.append(sorted(comp))

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def cmake_targets(root, files):
    """[(folder of the CMakeLists, kind, name, [deps])]."""
    call = re.compile(r"mtmarl_cc_(library|binary|test)\s*\((.*?)\)", re.S)
    keywords = {"NAME", "SRCS", "HDRS", "DEPS", "TORCH", "LABELS", "TIMEOUT",
                "NEEDS"}
    found = []
    for f in files:
        if not f.endswith("CMakeLists.txt"):
            continue
        text = re.sub(r"#[^\n]*", "", open(os.path.join(root, f)).read())
        for m in call.finditer(text):
            tokens = m.group(2).split()
            name, deps, current = None, [], None
            for t in tokens:
                if t in keywords:
                    current = t
                    continue
                if current == "NAME" and name is None:
                    name = t
                elif current == "DEPS":
                    deps.append(t)
            if name:
                found.append((os.path.dirname(f), m.group(1), name, deps))
    return found


def main():
    root = (sys.argv[1] if len(sys.argv) > 1 else
            os.environ.get("MTMARL_SOURCE_DIR") or
            os.path.dirname(os.path.dirname(os.path.dirname(
                os.path.abspath(__file__)))))
    floors = read_floors(root)
    problems = []
    if not floors:
        print("docs/architecture.md has no '## Floors' table")
        return 1
    files = source_files(root)
    edges = collections.defaultdict(set)
    for f in files:
        if not f.endswith((".cc", ".h")) or top(f) in EXEMPT or "/" not in f:
            continue
        lines = open(os.path.join(root, f), errors="replace").read().split("\n")
        folder = top(f)
        is_test = f.endswith("_test.cc") or "/testdata/" in f
        if folder not in floors:
            problems.append(f"{f}: folder {folder}/ is not in the floors table "
                            "of docs/architecture.md")
            continue
        for n, line in enumerate(lines, 1):
            m = INCLUDE.match(line)
            if not m:
                continue
            target = included_folder(root, m.group(1))
            if target is None:
                continue
            tf = top(target)
            if not is_test and tf != folder and tf not in floors[folder]:
                problems.append(f"{f}:{n}: includes {m.group(1)}: {folder}/ "
                                f"may not use {tf}/ (docs/architecture.md, "
                                "'Floors')")
            if not is_test and unit(target) != unit(f) and tf not in EXEMPT:
                edges[unit(f)].add(unit(target) if tf != "proto" else "proto")
        if (not is_test and len(lines) > MAX_LINES and
                not any("longer than 900 lines because" in l
                        for l in lines[:40])):
            problems.append(f"{f}: {len(lines)} lines; split it by "
                            "responsibility or say why in its header "
                            "(\"longer than 900 lines because ...\")")
    for comp in cycles(edges):
        problems.append("include cycle between folders: " + " <-> ".join(comp))
    targets = cmake_targets(root, files)
    home = {name: top(d) if d else "" for d, kind, name, deps in targets
            if kind != "test"}
    for d, kind, name, deps in targets:
        folder = top(d) if d else ""
        if kind == "test" or folder in EXEMPT or folder not in floors:
            continue
        for dep in deps:
            df = home.get(dep)
            if df and df != folder and df not in floors[folder] and df not in EXEMPT:
                problems.append(f"{d}/CMakeLists.txt: {name} links {dep} "
                                f"({df}/): {folder}/ may not use {df}/")
    for p in problems:
        print(p)
    if not problems:
        print(f"floors hold: {len(floors)} folders, {sum(len(v) for v in edges.values())} "
              "folder-to-folder include edges, no cycle")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
