#!/usr/bin/env python3
"""Joins the raw outputs of bench/run_all.sh into one Markdown table:
measure | ours | peer | ratio | target | met?  (min/median over repeats)."""
import glob
import json
import math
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
# The VecEnv row is the sampler's/evaluator's loop: one thread,
# buffers_persist (env_bench's vec1p column).
env, env_vec, env_agents = {}, {}, {}
for f in sorted(glob.glob(os.path.join(out, "env_*.txt"))):
    for line in open(f):
        parts = line.split()
        if len(parts) > 10 and parts[2] == "|" and "/" in parts[0]:
            env.setdefault(parts[0], []).append(si(parts[4]))
            env_vec.setdefault(parts[0], []).append(si(parts[9]))
            env_agents[parts[0]] = int(parts[1])
# The targets are for train tasks (and smax/10m_vs_11m); other tasks are in
# the growth fit below.
try:
    split = {t["name"]: t["split"] for t in json.loads(read("tasks.json"))}
except ValueError:
    split = {}
for task, vals in env.items():
    family = task.split("/")[0]
    target = 1e6 if task == "smax/10m_vs_11m" else (20e6 if family != "smax" else None)
    if target is None or (task != "smax/10m_vs_11m" and split.get(task, "train") != "train"):
        continue
    med = statistics.median(vals)
    add(f"env {task} agent-steps/s/core", minmed(vals), "", "", f">= {target:.3g}",
        "yes" if med >= target else "no")
    vec = env_vec.get(task, [])
    if vec:
        add(f"env {task} VecEnv (persist) agent-steps/s/core", minmed(vec), "", "",
            f">= {target:.3g}", "yes" if statistics.median(vec) >= target else "no")

# Training: ours vs the PyTorch peer on equal work (the peer's --work equal),
# same threads, allocator settings and repeats (run_all.sh). One number per
# process on each side: its mean ms per timed update; min / median over the
# processes (repeats).
TRAIN_TARGET = 0.8  # ours <= 0.8x the peer's time at every embed
MIX_TARGET = 3.0    # packed >= 3x faster than padded on these families' mixes
MIX_TARGET_FAMILIES = ("rware", "connector")


def train_rows(path_glob):
    """(embed, execution) -> [(ms, params, exec_params)] of train_bench outputs."""
    rows_ = {}
    for f in sorted(glob.glob(os.path.join(out, path_glob))):
        for line in open(f):
            parts = line.split()
            if len(parts) >= 5 and parts[0] in ("cpu", "cuda"):
                mode = parts[7] if len(parts) >= 8 else "packed"
                exec_params = int(parts[8]) if len(parts) >= 9 else None
                rows_.setdefault((int(parts[1]), mode), []).append(
                    (float(parts[3]), int(parts[2]), exec_params))
    return rows_


train, roof, gemm = {}, {}, {}
for (e, _), vals in train_rows("train_[0-9]*.txt").items():
    train.setdefault(e, []).extend(v[0] for v in vals)
for f in sorted(glob.glob(os.path.join(out, "train_[0-9]*.txt"))):
    for line in open(f):
        parts = line.split()
        if len(parts) >= 7 and parts[0] in ("cpu", "cuda"):
            roof.setdefault(int(parts[1]), []).append(
                (float(parts[5]), float(parts[6].rstrip("%"))))
        m = re.match(r"# gemm cpu \[\d+, (\d+)\].*: ([\d.]+) GFLOP/s", line)
        if m:
            gemm.setdefault(int(m.group(1)), []).append(float(m.group(2)))


def peer_runs(prefix):
    """embed -> [(ms per update, params, exec_params)] of PREFIX_<embed>_<n>.txt."""
    runs = {}
    for f in sorted(glob.glob(os.path.join(out, prefix + "_*.txt"))):
        for line in open(f):
            if line.startswith("{"):
                j = json.loads(line)
                ms = j.get("ms_per_update_mean", j["ms_per_update_median"])
                runs.setdefault(j["embed"], []).append(
                    (ms, j.get("params"), j.get("exec_params")))
    return runs


def params_check(ours, theirs):
    """'' if both sides count the same parameters, else why not."""
    o = {(p, x) for _, p, x in ours}
    t = {(p, x) for _, p, x in theirs}
    if len(o) == 1 and o == t:
        return ""
    return (f"FAIL: params (all, executed) ours {sorted(o)} != peer {sorted(t)}")


def compare(label, ours_glob, peer_prefix, verdict):
    ours_runs = {e: v for (e, _), v in train_rows(ours_glob).items()}
    peer = peer_runs(peer_prefix)
    for e in sorted(ours_runs):
        ours = [v[0] for v in ours_runs[e]]
        if e not in peer:
            add(f"train BC update ms (embed {e}), {label}", minmed(ours, "{:.1f}"), "n/a")
            continue
        theirs = [v[0] for v in peer[e]]
        ratio = statistics.median(ours) / statistics.median(theirs)
        bad = params_check(ours_runs[e], peer[e])
        met = ("yes" if ratio <= TRAIN_TARGET else "no") if verdict else ""
        add(f"train BC update ms (embed {e}, params {ours_runs[e][0][1]}, executed "
            f"{ours_runs[e][0][2]}), {label}", minmed(ours, "{:.1f}"),
            minmed(theirs, "{:.1f}"), f"{ratio:.2f}",
            f"<= {TRAIN_TARGET}x peer" if verdict else "", bad or met)


compare("equal work, our heap settings on both sides", "train_[0-9]*.txt", "peerheap", True)
compare("equal work, plain glibc on both sides", "trainglibc_[0-9]*.txt", "peer", False)

# Packed vs padded on the training mixes (bench/mixes.py): speedup = padded
# median / packed median; >= 3x on RWARE and Connector, LBF and SMAX reported.
mix_tasks = {}
for f in glob.glob(os.path.join(out, "mix_*_[0-9]*.txt")):
    fam = re.search(r"mix_(\w+?)_\d+\.txt$", f).group(1)
    m = re.search(r"# B=(\d+) T=(\d+) N=(\d+).*\n# real agents per task: (\S+)",
                  open(f).read())
    if m:
        mix_tasks[fam] = m.groups()
for fam in ("rware", "connector", "lbf", "smax"):
    rows_ = train_rows(f"mix_{fam}_[0-9]*.txt")
    for e in sorted({e for e, _ in rows_}):
        packed = [v[0] for v in rows_.get((e, "packed"), [])]
        padded = [v[0] for v in rows_.get((e, "padded"), [])]
        if not packed or not padded:
            continue
        speedup = statistics.median(padded) / statistics.median(packed)
        b, t, n, real = mix_tasks.get(fam, ("?",) * 4)
        verdict = fam in MIX_TARGET_FAMILIES
        add(f"train {fam} mix BC update ms, packed vs padded (embed {e}; B {b}, T {t}, "
            f"N_max {n}, real agents {real})", minmed(packed, "{:.1f}"),
            f"{minmed(padded, '{:.1f}')} (padded)", f"{speedup:.2f}x",
            f">= {MIX_TARGET:g}x" if verdict else "",
            ("yes" if speedup >= MIX_TARGET else "no") if verdict else "")
# The user-facing figure: ours packed vs the peer on the padded batch (it has
# no packing), RWARE mix, embed 64, our heap settings on both sides.
rw = train_rows("mix_rware_[0-9]*.txt").get((64, "packed"), [])
pm = peer_runs("peermix_rware").get(64, [])
if rw and pm:
    ours, theirs = [v[0] for v in rw], [v[0] for v in pm]
    add("train rware mix BC update ms (embed 64), ours packed vs peer padded",
        minmed(ours, "{:.1f}"), f"{minmed(theirs, '{:.1f}')} (peer, padded)",
        f"{statistics.median(ours) / statistics.median(theirs):.2f}", "", "")

# Roofline: achieved update FLOP/s vs this CPU's GEMM FLOP/s (same shape).
for e in sorted(roof):
    achieved = statistics.median(x[0] for x in roof[e])
    share = statistics.median(x[1] for x in roof[e])
    add(f"train update GFLOP/s (embed {e}) vs measured GEMM",
        f"{achieved:.1f}", f"{statistics.median(gemm.get(e, [0])):.1f} (GEMM)",
        f"{share:.0f}%", "", "")

# Sampler.
for line in read("sampler.txt").splitlines():
    if line.startswith("sampler") or "B=480" in line:
        continue
    m = re.match(r"(\S.*?)\s+(\d+)\s+([\d.]+)\s+(\d+)\s*$", line)
    if m and ("mmap" in m.group(1) or "zstd" in m.group(1) or "cache" in m.group(1)):
        add(f"sampler seq/s ({m.group(1).strip()})", m.group(4))

# Evaluation. The >= 30x target has one definition here, and its verdict is
# this script's: batched vs one episode at a time through the same evaluator
# and the same model path, the fast path (model::SableExecutor), which is the
# path the evaluator runs (eval_bench rows: task path mode episodes seconds
# cpu_s episodes/s ...). The reference path's ratio and the cross-path ratio
# (batched fast path vs one at a time over the net's recurrent API, what a
# hand-written loop would call) are printed for information, with no target.
EVAL_TARGET = 30
ev = {}
for line in read("eval.txt").splitlines():
    parts = line.split()
    if len(parts) >= 9 and parts[2] in ("batched", "single"):
        n, wall, cpu = int(parts[3]), float(parts[4]), float(parts[5])
        ev.setdefault((parts[0], parts[1]), {})[parts[2]] = (n, wall, cpu)


def rate(mode):
    """(episodes/s wall, episodes/s CPU) of an eval_bench row."""
    n, wall, cpu = mode
    return n / wall, (n / cpu if cpu > 0 else 0)


for (task, path), modes in sorted(ev.items()):
    if "batched" in modes and "single" in modes:
        (bw, bc), (sw, sc) = rate(modes["batched"]), rate(modes["single"])
        wall_ratio = bw / sw
        cpu_ratio = bc / sc if bc > 0 and sc > 0 else 0
        verdict = path == "fast"
        add(f"eval {task} episodes/s, {path} path, batched vs one at a time "
            f"(wall; CPU ratio)", f"{bw:.2f}", f"{sw:.2f} (one at a time)",
            f"{wall_ratio:.1f}x (cpu {cpu_ratio:.1f}x)",
            f">= {EVAL_TARGET}x" if verdict else "",
            ("yes" if wall_ratio >= EVAL_TARGET else "no") if verdict else "")
    if task == "rware/medium-32ag" and path == "fast" and "batched" in modes:
        n, wall, cpu = modes["batched"]
        add(f"eval rware/medium-32ag {n} episodes, embed 64 (s wall; CPU s)",
            f"{wall:.1f} ({cpu:.1f} CPU)", "", "", "<= 60", "yes" if wall <= 60 else "no")
for task in sorted({t for t, _ in ev}):
    fast, ref = ev.get((task, "fast"), {}), ev.get((task, "reference"), {})
    if "batched" in fast and "single" in ref:
        bw, sw = rate(fast["batched"])[0], rate(ref["single"])[0]
        add(f"eval {task} episodes/s, batched fast path vs one at a time over the "
            f"recurrent API (cross-path, no target)", f"{bw:.2f}", f"{sw:.2f} (one at a time)",
            f"{bw / sw:.1f}x", "", "")

# Coordinator: ours vs the raw gRPC floor (an empty unary Ping in the same
# process, same threads, clients and channels).
c = read("coord.txt")
m = re.search(r"heartbeats: (\d+) workers, \d+ RPCs in [\d.]+ s = (\d+) RPC/s; p50 ([\d.]+) ms, "
              r"p99 ([\d.]+) ms", c)
fl = re.search(r"ping floor: \d+ workers, \d+ RPCs in [\d.]+ s = (\d+) RPC/s; p50 ([\d.]+) ms, "
               r"p99 ([\d.]+) ms.*?; ([\d.]+) us CPU per RPC", c)
cpu = re.search(r"heartbeats: ([\d.]+) us CPU per RPC", c)
if m:
    rps = float(m.group(2))
    add(f"coord heartbeat RPC/s ({m.group(1)} workers, closed loop)", m.group(2),
        f"{fl.group(1)} (ping floor)" if fl else "",
        f"{rps / float(fl.group(1)):.2f}" if fl else "", ">= 5000",
        "yes" if rps >= 5000 else "no")
    add("coord heartbeat p99 ms (closed loop)", m.group(4),
        f"{fl.group(3)} (ping floor)" if fl else "", "", "< 20",
        "yes" if float(m.group(4)) < 20 else "no")
if cpu:
    add("coord heartbeat CPU us per RPC (client+server)", cpu.group(1),
        f"{fl.group(4)} (ping floor)" if fl else "",
        f"{float(cpu.group(1)) / float(fl.group(4)):.2f}" if fl else "", "", "")
pm = re.search(r"paced at (\d+) RPC/s offered: heartbeat p50 ([\d.]+) / p99 ([\d.]+) ms vs "
               r"ping floor p50 ([\d.]+) / p99 ([\d.]+) ms", c)
if pm:
    add(f"coord heartbeat p99 ms (paced at {pm.group(1)} RPC/s)", pm.group(3),
        f"{pm.group(5)} (ping floor)", "", "< 20", "yes" if float(pm.group(3)) < 20 else "no")
m = re.search(r"submit: (\d+) jobs \((\d+) cells\) in ([\d.]+) s wall, ([\d.]+) s CPU", c)
if m:
    add(f"coord submit s ({m.group(1)} jobs; CPU {m.group(4)} s)", m.group(3), "", "", "< 2",
        "yes" if float(m.group(3)) < 2 else "no")
for m in re.finditer(r"query (.+?)\s+\d+ groups from\s+(\d+) values: median ([\d.]+) ms wall", c):
    add(f"coord query ms ({m.group(1).strip()}, {m.group(2)} values)", m.group(3), "", "", "< 200",
        "yes" if float(m.group(3)) < 200 else "no")

# Growth: cost ~ size^k fitted (least squares in log-log) over >= 3 sizes.


def fit(points):
    """points: [(size, cost)] -> exponent k of cost ~ size^k."""
    pts = [(math.log(x), math.log(y)) for x, y in points if x > 0 and y > 0]
    if len(set(x for x, _ in pts)) < 3:
        return None
    mx = sum(x for x, _ in pts) / len(pts)
    my = sum(y for _, y in pts) / len(pts)
    sxx = sum((x - mx) ** 2 for x, _ in pts)
    return sum((x - mx) * (y - my) for x, y in pts) / sxx


growth = []  # (cost, size axis, points, k)


def grow(cost, axis, points):
    k = fit(points)
    if k is not None:
        pts = ", ".join(f"{x:g}: {y:.3g}" for x, y in sorted(points))
        growth.append((cost, axis, pts, f"{k:.2f}"))


# Agents: ns per env-step (raw, single thread) vs N, per family.
by_family = {}
for task, vals in env.items():
    n = env_agents.get(task)
    if n:
        by_family.setdefault(task.split("/")[0], {}).setdefault(n, []).append(
            1e9 * n / statistics.median(vals))
for fam, pts in sorted(by_family.items()):
    grow(f"{fam} ns per env-step (raw)", "agents N",
         [(n, statistics.median(v)) for n, v in pts.items()])
grow("train update ms (B fixed)", "embed dim",
     [(e, statistics.median(v)) for e, v in train.items()])
batch_pts = {}
for f in glob.glob(os.path.join(out, "train_batch_*.txt")):
    b = int(re.search(r"train_batch_(\d+)", f).group(1))
    for line in open(f):
        parts = line.split()
        if len(parts) >= 5 and parts[0] == "cpu":
            batch_pts.setdefault(b, []).append(float(parts[3]))
m = re.search(r"B=(\d+)", read("train_1.txt"))
if m and 64 in train:
    batch_pts.setdefault(int(m.group(1)), []).extend(train[64])
grow("train update ms (embed 64)", "batch B",
     [(b, statistics.median(v)) for b, v in batch_pts.items()])
nmax_pts = {}
for f in glob.glob(os.path.join(out, "nmax_*_[0-9]*.txt")):
    nmax = int(re.search(r"nmax_(\d+)_\d+\.txt$", f).group(1))
    for (e, mode), vals in train_rows(os.path.basename(f)).items():
        nmax_pts.setdefault(mode, {}).setdefault(nmax, []).extend(v[0] for v in vals)
for mode in ("packed", "padded"):
    if mode in nmax_pts:
        grow(f"train rware mix update ms, {mode} (embed 64; flat = k near 0)", "N_max",
             [(n, statistics.median(v)) for n, v in nmax_pts[mode].items()])
task_pts = {}
for f in glob.glob(os.path.join(out, "sampler_tasks_*.txt")):
    k = int(re.search(r"sampler_tasks_(\d+)", f).group(1))
    for line in open(f):
        if line.startswith("zstd+cache, prefetch 0"):
            task_pts[k] = 1e3 / float(line.split()[-2])  # ms per batch
grow("sampler ms per B=480 batch (zstd+cache)", "training tasks",
     list(task_pts.items()))
w_pts, w_cpu = {}, {}
for f in glob.glob(os.path.join(out, "coord*.txt")):
    c = open(f).read()
    m = re.search(r"heartbeats: (\d+) workers, \d+ RPCs in [\d.]+ s = (\d+) RPC/s; "
                  r"p50 ([\d.]+) ms", c)
    if m:
        w_pts[int(m.group(1))] = float(m.group(3))
        mc = re.search(r"heartbeats: ([\d.]+) us CPU per RPC", c)
        if mc:
            w_cpu[int(m.group(1))] = float(mc.group(1))
grow("coord heartbeat p50 ms", "workers", list(w_pts.items()))
grow("coord CPU us per RPC", "workers", list(w_cpu.items()))

print(read("hardware.txt").strip())
print()
print("| measure | ours (min / median) | peer | ratio | target | met? |")
print("|---|---|---|---|---|---|")
for r in rows:
    print("| " + " | ".join(str(x) for x in r) + " |")
if growth:
    print()
    print("Growth (cost ~ size^k, least-squares fit in log-log; k = 1 is linear):")
    print()
    print("| cost | size axis | size: cost | k |")
    print("|---|---|---|---|")
    for g in growth:
        print("| " + " | ".join(g) + " |")
