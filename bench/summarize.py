#!/usr/bin/env python3
"""Joins the raw outputs of bench/run_all.sh into one Markdown table:
measure | ours | peer | ratio | target | met?  (min/median over repeats)."""
import glob
import json
import os
import re
import statistics
import sys

out = sys.argv[1]


def read(name):
    p = os.path.join(out, name)
    return open(p).read() if os.path.exists(p) else ""


def si(text):
    m = re.match(r"([\d.]+)([kMG]?)", text)
    return float(m.group(1)) * {"": 1, "k": 1e3, "M": 1e6, "G": 1e9}[m.group(2)]


rows = []  # (measure, ours, peer, ratio, target, met)


def add(measure, ours, peer="", ratio="", target="", met=""):
    rows.append((measure, ours, peer, ratio, target, met))


def minmed(values, fmt="{:.3g}"):
    if not values:
        return "n/a"
    return f"{fmt.format(min(values))} / {fmt.format(statistics.median(values))}"


# Environments: raw agent-steps/s per core (max over repeats is the least
# disturbed; we report min / median as elsewhere).
env = {}
for f in sorted(glob.glob(os.path.join(out, "env_*.txt"))):
    for line in open(f):
        parts = line.split()
        if len(parts) > 10 and parts[2] == "|" and "/" in parts[0]:
            env.setdefault(parts[0], []).append(si(parts[4]))
for task, vals in env.items():
    family = task.split("/")[0]
    target = 1e6 if task == "smax/10m_vs_11m" else (20e6 if family != "smax" else None)
    if target is None:
        continue
    med = statistics.median(vals)
    add(f"env {task} agent-steps/s/core", minmed(vals), "", "", f">= {target:.3g}",
        "yes" if med >= target else "no")

# Training: ours vs the PyTorch peer at equal embed, batch, threads.
train = {}
for f in sorted(glob.glob(os.path.join(out, "train_*.txt"))):
    for line in open(f):
        parts = line.split()
        if len(parts) == 5 and parts[0] in ("cpu", "cuda"):
            train.setdefault(int(parts[1]), []).append(float(parts[3]))
peer = {}
for f in sorted(glob.glob(os.path.join(out, "peer_*.txt"))):
    for line in open(f):
        if line.startswith("{"):
            j = json.loads(line)
            peer.setdefault(j["embed"], []).append(j["ms_per_update_median"])
for e in sorted(train):
    ours = statistics.median(train[e])
    theirs = statistics.median(peer[e]) if e in peer else None
    add(f"train BC update ms (embed {e})", minmed(train[e], "{:.1f}"),
        minmed(peer.get(e, []), "{:.1f}") if theirs else "n/a",
        f"{ours / theirs:.2f}" if theirs else "", "ours <= peer" if theirs else "",
        ("yes" if ours <= theirs else "no") if theirs else "")

# Sampler.
for line in read("sampler.txt").splitlines():
    if line.startswith("sampler") or "B=480" in line:
        continue
    m = re.match(r"(\S.*?)\s+(\d+)\s+([\d.]+)\s+(\d+)\s*$", line)
    if m and ("mmap" in m.group(1) or "zstd" in m.group(1) or "cache" in m.group(1)):
        add(f"sampler seq/s ({m.group(1).strip()})", m.group(4))

# Evaluation: batched vs one episode at a time.
ev = {}
for line in read("eval.txt").splitlines():
    parts = line.split()
    if len(parts) >= 6 and parts[1] in ("batched", "single"):
        ev.setdefault(parts[0], {})[parts[1]] = (float(parts[3]), float(parts[4]), int(parts[2]))
for task, modes in ev.items():
    if "batched" in modes and "single" in modes:
        b, s = modes["batched"][1], modes["single"][1]
        add(f"eval {task} episodes/s", f"{b:.2f}", f"{s:.2f} (single)", f"{b / s:.1f}x",
            ">= 30x", "yes" if b / s >= 30 else "no")
    if task == "rware/medium-32ag" and "batched" in modes:
        secs, rate, n = modes["batched"]
        t320 = 320 / rate
        add("eval rware/medium-32ag 320 episodes s (embed 64)", f"{t320:.1f}", "", "", "<= 60",
            "yes" if t320 <= 60 else "no")

# Coordinator.
c = read("coord.txt")
m = re.search(r"heartbeats: (\d+) workers, \d+ RPCs in [\d.]+ s = (\d+) RPC/s; p50 ([\d.]+) ms, p99 ([\d.]+) ms", c)
if m:
    add(f"coord heartbeat RPC/s ({m.group(1)} workers)", m.group(2), "", "", ">= 5000",
        "yes" if float(m.group(2)) >= 5000 else "no")
    add("coord heartbeat p99 ms", m.group(4), "", "", "< 20", "yes" if float(m.group(4)) < 20 else "no")
m = re.search(r"submit: (\d+) jobs \((\d+) cells\) in ([\d.]+) s wall", c)
if m:
    add(f"coord submit s ({m.group(1)} jobs)", m.group(3), "", "", "< 2",
        "yes" if float(m.group(3)) < 2 else "no")
for m in re.finditer(r"query (.+?)\s+\d+ groups from\s+(\d+) values: median ([\d.]+) ms wall", c):
    add(f"coord query ms ({m.group(1).strip()}, {m.group(2)} values)", m.group(3), "", "", "< 200",
        "yes" if float(m.group(3)) < 200 else "no")

print(read("hardware.txt").strip())
print()
print("| measure | ours (min / median) | peer | ratio | target | met? |")
print("|---|---|---|---|---|---|")
for r in rows:
    print("| " + " | ".join(str(x) for x in r) + " |")
