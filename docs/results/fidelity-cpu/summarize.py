#!/usr/bin/env python3
"""Summary of the issue-16 measurement (run.sh): mean normalised return on the
held-out test tasks per env, algorithm and variant, over seeds.

Input: `mtctl --format json results --raw --split all` of the before and the
after runs. Per (variant, seed) the test tasks' normalised returns are
averaged (tasks weighted equally), then mean and standard deviation over the
seeds; the last column is the difference to this issue's defaults."""
import argparse
import json
import statistics
from collections import defaultdict

VARIANTS = {  # (zero_token_after_pad, agent_id, obs_standardisation) -> name
    (False, False, False): "after: this issue's defaults",
    (True, False, False): "after: item 2 undone (zero token after a pad)",
    (False, True, False): "after: item 4 undone (agent ids on)",
    (False, False, True): "after: item 5 on (observation z-scores)",
}


def flag(row, key):
    v = row.get("ablations." + key)
    return v in (True, "true", "True", 1)


def load(path, label):
    with open(path) as f:
        rows = json.load(f)
    out = defaultdict(lambda: defaultdict(list))  # (env, algo, variant) -> seed -> [norm]
    for r in rows:
        if r.get("split") != "test" or r.get("normalized") is None:
            continue
        if label == "before":
            variant = "before: defaults before issue 16"
        else:
            key = (flag(r, "zero_token_after_pad"), flag(r, "agent_id"),
                   flag(r, "obs_standardisation"))
            variant = VARIANTS.get(key, "after: other " + str(key))
        out[(r["env"], r["algo"], variant)][r["seed"]].append(float(r["normalized"]))
    return out


def main():
    p = argparse.ArgumentParser()
    p.add_argument("before")
    p.add_argument("after")
    p.add_argument("--before-commit", default="?")
    p.add_argument("--after-commit", default="?")
    a = p.parse_args()
    groups = {**load(a.before, "before"), **load(a.after, "after")}
    cells = {}
    for key, by_seed in groups.items():
        per_seed = [statistics.fmean(v) for v in by_seed.values()]
        sd = statistics.stdev(per_seed) if len(per_seed) > 1 else float("nan")
        cells[key] = (statistics.fmean(per_seed), sd, len(per_seed))
    print(f"Before: commit {a.before_commit}; after: commit {a.after_commit}.\n")
    print("| env | algorithm | variant | test normalised return (mean ± sd over seeds) | seeds | vs defaults |")
    print("|---|---|---|---|---|---|")
    for key in sorted(cells):
        env, algo, variant = key
        mean, sd, n = cells[key]
        base = cells.get((env, algo, VARIANTS[(False, False, False)]))
        delta = f"{mean - base[0]:+.3f}" if base and variant != VARIANTS[(False, False, False)] else ""
        print(f"| {env} | {algo} | {variant} | {mean:.3f} ± {sd:.3f} | {n} | {delta} |")


if __name__ == "__main__":
    main()
