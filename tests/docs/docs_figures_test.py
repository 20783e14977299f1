#!/usr/bin/env python3
"""Every figure block in docs/performance.md and every record in docs/results/
names the commit and the command that produced it (docs/performance.md "How
figures are recorded").

A figure block is a Markdown table, or a fenced block that is not a shell,
YAML or JSON listing, with a digit in it. Its section (from the heading above
it to the block's end) must name a commit, a 7 to 40 hex-digit git hash (it
must resolve to a commit when the source tree is a full git clone), and a
command (a code span or shell block naming a program: bench/..., bin/...,
env_bench, mtctl, ...). A record in docs/results/<name>/ is its README.md,
which covers the files beside it (report outputs); it must name a commit and
its commands the same way.

Usage: docs_figures_test.py [SOURCE_DIR]   (default: $MTMARL_SOURCE_DIR, else
the tree this file is in). Exit 0 when every block passes, else 1 with one
line per block: file:line, what is missing.
"""
import os
import re
import subprocess
import sys

HASH = re.compile(r"(?<![0-9A-Za-z_./-])([0-9a-f]{7,40})(?![0-9A-Za-z_-])")
PROGRAMS = (r"bench/|bin/|build/|deploy/|examples/|tests/|\./|mtctl|mtcoord|mtworker|mteval|"
            r"mtdata|mtenv|env_bench|train_bench|eval_bench|coord_bench|sampler_bench|ctest|"
            r"cmake|python3|perf |taskset")
COMMAND = re.compile(r"`(?:" + PROGRAMS + r")[^`]*`|^```(?:bash|sh|console)\s*$", re.M)
UNFIGURED_FENCES = ("bash", "sh", "console", "yaml", "json")


def is_hash(word):
    # A hash has a digit and a letter; plain numbers and words are not hashes.
    return re.search(r"[0-9]", word) and re.search(r"[a-f]", word)


class Commits:
    """Checks that a hash names a commit when `root` is a full git clone."""

    def __init__(self, root):
        self.root = root
        self.usable = False
        try:
            r = subprocess.run(["git", "-C", root, "rev-parse", "--is-shallow-repository"],
                               capture_output=True, text=True, timeout=30)
            self.usable = r.returncode == 0 and r.stdout.strip() == "false"
        except (OSError, subprocess.TimeoutExpired):
            pass

    def exists(self, h):
        if not self.usable:
            return True
        r = subprocess.run(["git", "-C", self.root, "cat-file", "-e", h + "^{commit}"],
                           capture_output=True, timeout=30)
        return r.returncode == 0


def commits_in(text):
    return [h for h in HASH.findall(text) if is_hash(h)]


def figure_blocks(lines):
    """Yields (start, end) line indexes (end exclusive) of figure blocks."""
    i = 0
    while i < len(lines):
        line = lines[i]
        fence = re.match(r"^```\s*(\S*)", line)
        if fence:
            j = i + 1
            while j < len(lines) and not lines[j].startswith("```"):
                j += 1
            body = "\n".join(lines[i + 1:j])
            if fence.group(1) not in UNFIGURED_FENCES and re.search(r"\d", body):
                yield i, j + 1
            i = j + 1
            continue
        if line.startswith("|"):
            j = i
            while j < len(lines) and lines[j].startswith("|"):
                j += 1
            # Body rows: after the header and the |---| separator.
            if re.search(r"\d", "\n".join(lines[i + 2:j])):
                yield i, j
            i = j
            continue
        i += 1


def section_start(lines, at):
    for k in range(at, -1, -1):
        if lines[k].startswith("#"):
            return k
    return 0


def check_figures(path, rel, commits, problems):
    lines = open(path, encoding="utf-8").read().split("\n")
    count = 0
    for start, end in figure_blocks(lines):
        count += 1
        text = "\n".join(lines[section_start(lines, start):end])
        check_text(text, f"{rel}:{start + 1}", "figure block", commits, problems)
    return count


def check_text(text, where, what, commits, problems):
    found = commits_in(text)
    if not found:
        problems.append(f"{where}: {what} names no commit (a git hash in its section)")
    else:
        missing = [h for h in found if not commits.exists(h)]
        if len(missing) == len(found):
            problems.append(f"{where}: {what}: {', '.join(missing)} is not a commit of this "
                            "repository")
    if not COMMAND.search(text):
        problems.append(f"{where}: {what} names no command (a code span or shell block "
                        "naming the program that produced it)")


def main():
    root = (sys.argv[1] if len(sys.argv) > 1 else
            os.environ.get("MTMARL_SOURCE_DIR") or
            os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
    commits = Commits(root)
    problems = []
    perf = os.path.join(root, "docs", "performance.md")
    blocks = check_figures(perf, "docs/performance.md", commits, problems)
    results = os.path.join(root, "docs", "results")
    records = 0
    for name in sorted(os.listdir(results)):
        record = os.path.join(results, name)
        if not os.path.isdir(record):
            continue
        records += 1
        readme = os.path.join(record, "README.md")
        if not os.path.exists(readme):
            problems.append(f"docs/results/{name}: no README.md naming commit and command")
            continue
        text = open(readme, encoding="utf-8").read()
        check_text(text, f"docs/results/{name}/README.md", "record", commits, problems)
        blocks += check_figures(readme, f"docs/results/{name}/README.md", commits, problems)
    if blocks == 0 or records == 0:
        problems.append(f"found {blocks} figure blocks and {records} records: the check "
                        "reads nothing")
    for p in problems:
        print(p)
    print(f"docs_figures_test: {blocks} figure blocks, {records} records, "
          f"{len(problems)} problems; git check {'on' if commits.usable else 'off'}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
