#!/usr/bin/env python3
"""No source or doc file cites the developers' specs, which do not ship with
the repository: facts the code relies on live in docs/, and comments point
there.

A citation is a path into the specs folder ("specs/...", "shared/specs"), a
spec section ("spec §1.4", "envs spec §8 e", "spec envs.md §3",
"spec `models.md` §10", "the spec's §5.3"), or a family spec by name
("models spec", "orchestration spec"), also when a comment wraps it over two lines.

It also checks the pointers that replaced them: every "docs/<page>.md, '<section>'"
written on one line must name a page of docs/ and the start of one of its headings, and
every Markdown link "<page>.md#<anchor>" inside docs/ must name a heading's GitHub anchor.

Usage: no_spec_refs_test.py [SOURCE_DIR]   (default: $MTMARL_SOURCE_DIR, else
the tree this file is in). Files: `git ls-files` in a git checkout, else every
file under SOURCE_DIR except build*/ and hidden folders. Exit 0 when no file
cites the specs and every pointer resolves, else 1 with one line per
problem: file:line: text.
"""
import os
import re
import subprocess
import sys

SUFFIXES = (".cc", ".h", ".txt", ".py", ".sh", ".md", ".yaml", ".yml", ".cmake",
            ".proto", ".in")
CITATION = re.compile(
    r"specs/|shared/specs"
    r"|\bspec(?:'s|s)?\b[^\n§]{0,25}§"
    r"|\b(?:envs|models|orchestration) spec\b"
    r"|\bspec `?(?:envs|models|orchestration)\.md",
    re.IGNORECASE)
POINTER = re.compile(r"docs/([\w.-]+\.md),? '([^'\n]+)'")
LINK = re.compile(r"\]\(([\w.-]+\.md)#([\w-]+)\)")
CONTINUATION = re.compile(r"^\s*(?://+|#+|\*)?\s*")
SELF = os.path.join("tests", "docs", "no_spec_refs_test.py")


def anchor(heading):
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to '-'."""
    return re.sub(r"[^\w\- ]", "", heading.lower()).replace(" ", "-")


def headings(root, page, cache={}):
    """The heading texts of docs/<page>, or None when there is no such page."""
    if page not in cache:
        try:
            with open(os.path.join(root, "docs", page), encoding="utf-8") as f:
                cache[page] = [re.sub(r"^#+\s*", "", line).strip()
                               for line in f.read().splitlines() if line.startswith("#")]
        except OSError:
            cache[page] = None
    return cache[page]


def tracked_files(root):
    try:
        out = subprocess.run(["git", "-C", root, "ls-files", "-z"], check=True,
                             capture_output=True).stdout.decode()
        return [f for f in out.split("\0") if f]
    except (OSError, subprocess.CalledProcessError):
        files = []
        for dirpath, dirnames, filenames in os.walk(root):
            dirnames[:] = [d for d in dirnames
                           if not d.startswith(".") and not d.startswith("build")]
            for name in filenames:
                files.append(os.path.relpath(os.path.join(dirpath, name), root))
        return files


def main():
    root = (sys.argv[1] if len(sys.argv) > 1 else
            os.environ.get("MTMARL_SOURCE_DIR") or
            os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
    problems = []
    checked = 0
    for rel in sorted(tracked_files(root)):
        if not rel.endswith(SUFFIXES) and os.path.basename(rel) != "CMakeLists.txt":
            continue
        if os.path.normpath(rel) == SELF:
            continue  # this file names the patterns it looks for
        path = os.path.join(root, rel)
        try:
            with open(path, encoding="utf-8", errors="replace") as f:
                lines = f.read().splitlines()
        except OSError:
            continue  # listed by git but absent from this tree
        checked += 1
        for number, line in enumerate(lines, 1):
            if CITATION.search(line):
                problems.append(f"{rel}:{number}: {line.strip()}")
            elif number < len(lines):
                # A citation wrapped over two comment lines ("(spec" / "// §1.6)").
                following = CONTINUATION.sub("", lines[number])
                if (not CITATION.search(following) and
                        CITATION.search(line.rstrip() + " " + following)):
                    problems.append(f"{rel}:{number}-{number + 1}: {line.strip()} "
                                    f"{following.strip()}")
            for m in LINK.finditer(line) if rel.startswith("docs/") else ():
                heads = headings(root, m.group(1))
                if heads is None or m.group(2) not in [anchor(h) for h in heads]:
                    problems.append(f"{rel}:{number}: no heading with anchor "
                                    f"'{m.group(1)}#{m.group(2)}': {line.strip()}")
            for m in POINTER.finditer(line):
                page, section = m.group(1), m.group(2)
                heads = headings(root, page)
                if heads is None:
                    problems.append(f"{rel}:{number}: no page docs/{page}: {line.strip()}")
                elif not any(h.startswith(section) for h in heads):
                    problems.append(f"{rel}:{number}: docs/{page} has no heading "
                                    f"'{section}': {line.strip()}")
    if checked == 0:
        print(f"no source files found under {root}")
        return 1
    for p in problems:
        print(p)
    if problems:
        print(f"{len(problems)} problem(s): cite docs/ (the developers' specs do not ship), "
              "and name an existing docs/ page and heading")
        return 1
    print(f"ok: {checked} files, no spec citations, every docs/ pointer resolves")
    return 0


if __name__ == "__main__":
    sys.exit(main())
