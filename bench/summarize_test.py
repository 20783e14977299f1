#!/usr/bin/env python3
"""bench/summarize.py's evaluation verdict on a synthetic run: the >= 30x
target is judged on one row per task (batched vs one at a time through the
same fast path), never on the reference path or on a cross-path division."""
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))


def eval_line(task, path, mode, episodes, seconds):
    rate = episodes / seconds
    return (f"{task:<20} {path:<9} {mode:>7} {episodes:>8d} {seconds:9.2f} {seconds:9.2f} "
            f"{rate:10.2f} {0:9.0f} {0:8.1f}\n")


def summarize(lines):
    with tempfile.TemporaryDirectory() as out:
        with open(os.path.join(out, "eval.txt"), "w") as f:
            f.write("# eval_bench: synthetic\n")
            f.writelines(lines)
        text = subprocess.run([sys.executable, os.path.join(HERE, "summarize.py"), out],
                              check=True, capture_output=True, text=True).stdout
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 6 and cells[0].startswith("eval "):
            rows[cells[0]] = cells
    return rows


def check(cond, what):
    if not cond:
        print("FAIL:", what)
        sys.exit(1)


def main():
    # Fast path 4x batched vs single; reference single is 40x slower than
    # the fast path batched (a cross-path division would say "met").
    task = "lbf/17x17-8p-10f"
    rows = summarize([
        eval_line(task, "fast", "batched", 320, 1.0),   # 320 episodes/s
        eval_line(task, "fast", "single", 4, 0.05),     # 80 episodes/s
        eval_line(task, "reference", "batched", 320, 2.0),
        eval_line(task, "reference", "single", 4, 0.5),  # 8 episodes/s
    ])
    verdicts = {k: v for k, v in rows.items() if v[4]}
    check(len(verdicts) == 1, f"one row with a >= 30x target, got {sorted(verdicts)}")
    (name, cells), = verdicts.items()
    check("fast path, batched vs one at a time" in name, f"the verdict row is {name!r}")
    check(cells[3].startswith("4.0x"), f"fast-path ratio 4.0x, got {cells[3]!r}")
    check(cells[4] == ">= 30x" and cells[5] == "no", f"verdict not met, got {cells}")
    cross = [v for k, v in rows.items() if "cross-path" in k]
    check(len(cross) == 1 and cross[0][3] == "40.0x" and cross[0][5] == "",
          f"cross-path row informational 40.0x, got {cross}")
    # A fast path that does batch 30x or more is met.
    rows = summarize([
        eval_line(task, "fast", "batched", 320, 1.0),
        eval_line(task, "fast", "single", 4, 0.4),  # 10 episodes/s: 32x
    ])
    (cells,) = [v for v in rows.values() if v[4]]
    check(cells[3].startswith("32.0x") and cells[5] == "yes", f"32x is met, got {cells}")
    print("summarize_test: ok")


if __name__ == "__main__":
    main()
