#!/usr/bin/env python3
"""Prints train_bench's arguments for one family's training mix, from the task
registry (`mtenv list --format json`): the real agent count of every train
task (--real-agents, one task each), padded to the family's N_max over all its
tasks (--agents, the sampler's layout), with the family's widest observation
and largest action count (--obs, --actions).

  bench/mixes.py TASKS_JSON FAMILY [--nmax N]   (--nmax overrides --agents)
"""
import argparse
import json


def mix_args(tasks, family, nmax=None):
    fam = [t for t in tasks if t["family"] == family]
    train = [t["spec"]["num_agents"] for t in fam if t["split"] == "train"]
    if not train:
        raise SystemExit(f"mixes.py: no train tasks of family {family!r}")
    n = nmax if nmax else max(t["spec"]["num_agents"] for t in fam)
    if n < max(train):
        raise SystemExit(f"mixes.py: --nmax {n} < the mix's largest task ({max(train)})")
    obs = max(t["spec"]["obs_dim"] for t in fam)
    actions = max(t["spec"]["num_actions"] for t in fam)
    return (f"--agents {n} --obs {obs} --actions {actions} "
            f"--real-agents {','.join(str(a) for a in train)}")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("tasks_json")
    ap.add_argument("family")
    ap.add_argument("--nmax", type=int)
    args = ap.parse_args()
    with open(args.tasks_json) as f:
        print(mix_args(json.load(f), args.family, args.nmax))


if __name__ == "__main__":
    main()
