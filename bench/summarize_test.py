#!/usr/bin/env python3
"""bench/summarize.py's verdicts on synthetic runs: the evaluation >= 30x
target is judged on one row per task (batched vs one at a time through the
same fast path), never on the reference path or on a cross-path division; the
training verdict (ours <= 0.8x the peer on equal work) fails a row whose
parameter counts differ; packed vs padded speedups on the training mixes
(>= 3x on RWARE and Connector only) and the growth fit against N_max."""
import os
import subprocess
import sys
import tempfile

HERE = os.path.dirname(os.path.abspath(__file__))


def eval_line(task, path, mode, episodes, seconds):
    rate = episodes / seconds
    return (f"{task:<20} {path:<9} {mode:>7} {episodes:>8d} {seconds:9.2f} {seconds:9.2f} "
            f"{rate:10.2f} {0:9.0f} {0:8.1f}\n")


def run_summarize(files):
    """files: name -> text, written to one output folder; returns the table."""
    with tempfile.TemporaryDirectory() as out:
        for name, text in files.items():
            with open(os.path.join(out, name), "w") as f:
                f.write(text)
        return subprocess.run([sys.executable, os.path.join(HERE, "summarize.py"), out],
                              check=True, capture_output=True, text=True).stdout


def table(text, prefix, width=6):
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == width and cells[0].startswith(prefix):
            rows[cells[0]] = cells
    return rows


def summarize(lines):
    return table(run_summarize({"eval.txt": "# eval_bench: synthetic\n" + "".join(lines)}),
                 "eval ")


def train_out(rows, header=""):
    """train_bench output: rows of (embed, params, ms, execution, exec_params)."""
    text = "# train_bench: synthetic\n" + header
    text += "device  embed params ms/update updates/s GFLOP/s of_gemm execution exec_params\n"
    for e, p, ms, mode, x in rows:
        text += f"cpu {e} {p} {ms} {1e3 / ms:.3f} 10.0 10.0% {mode} {x}\n"
    return text


def peer_out(embed, ms, params, exec_params):
    return ('{"embed": %d, "ms_per_update_median": 1, "ms_per_update_mean": %g, '
            '"params": %d, "exec_params": %d}\n' % (embed, ms, params, exec_params))


def check_train():
    # Ours 70 / 80 ms, the peer 100 ms (ratio 0.75: met) at embed 64; at embed
    # 128 ours 90 vs 100 (0.90: not met); the glibc pair has no target.
    files = {
        "train_1.txt": train_out([(64, 1000, 70, "packed", 800), (128, 3000, 90, "packed", 2000)]),
        "train_2.txt": train_out([(64, 1000, 80, "packed", 800), (128, 3000, 90, "packed", 2000)]),
        "peerheap_64_1.txt": peer_out(64, 100, 1000, 800),
        "peerheap_128_1.txt": peer_out(128, 100, 3000, 2000),
        "trainglibc_1.txt": train_out([(64, 1000, 200, "packed", 800)]),
        "peer_64_1.txt": peer_out(64, 100, 1000, 800),
    }
    rows = table(run_summarize(files), "train BC update ms")
    (v64,) = [v for k, v in rows.items() if "embed 64," in k and "our heap" in k]
    check(v64[3] == "0.75" and v64[4] == "<= 0.8x peer" and v64[5] == "yes",
          f"embed 64: 0.75x is met, got {v64}")
    (v128,) = [v for k, v in rows.items() if "embed 128," in k and "our heap" in k]
    check(v128[3] == "0.90" and v128[5] == "no", f"embed 128: 0.90x is not met, got {v128}")
    (glibc,) = [v for k, v in rows.items() if "plain glibc" in k]
    check(glibc[3] == "2.00" and glibc[4] == "" and glibc[5] == "",
          f"the glibc pair has no verdict, got {glibc}")
    # A peer that runs more modules (more executed parameters) fails the row,
    # however fast ours is.
    files["peerheap_64_1.txt"] = peer_out(64, 1000, 1000, 900)
    rows = table(run_summarize(files), "train BC update ms")
    (v64,) = [v for k, v in rows.items() if "embed 64," in k and "our heap" in k]
    check(v64[5].startswith("FAIL: params"), f"unequal params fail the row, got {v64}")


def check_mixes():
    hdr = lambda n, real: f"# B=24 T=20 N={n} O=66 A=5\n# real agents per task: {real} (padded)\n"
    files = {
        "mix_rware_1.txt": train_out([(64, 1, 100, "packed", 1), (64, 1, 400, "padded", 1)],
                                     hdr(32, "2,4,8")),
        "mix_rware_2.txt": train_out([(64, 1, 120, "packed", 1), (64, 1, 440, "padded", 1)],
                                     hdr(32, "2,4,8")),
        "mix_connector_1.txt": train_out([(64, 1, 100, "packed", 1), (64, 1, 250, "padded", 1)],
                                         hdr(45, "4,3")),
        "mix_lbf_1.txt": train_out([(64, 1, 100, "packed", 1), (64, 1, 150, "padded", 1)],
                                   hdr(8, "2,3")),
    }
    for nmax, packed, padded in ((8, 100, 100), (16, 101, 200), (32, 99, 400)):
        files[f"nmax_{nmax}_1.txt"] = train_out([(64, 1, packed, "packed", 1),
                                                 (64, 1, padded, "padded", 1)])
    text = run_summarize(files)
    rows = table(text, "train ")
    (rw,) = [v for k, v in rows.items() if k.startswith("train rware mix") and "N_max 32" in k]
    # medians: packed 110, padded 420 -> 3.82x
    check(rw[3] == "3.82x" and rw[4] == ">= 3x" and rw[5] == "yes", f"rware 3.82x met, got {rw}")
    (cn,) = [v for k, v in rows.items() if k.startswith("train connector mix")]
    check(cn[3] == "2.50x" and cn[5] == "no", f"connector 2.5x not met, got {cn}")
    (lb,) = [v for k, v in rows.items() if k.startswith("train lbf mix")]
    check(lb[3] == "1.50x" and lb[4] == "" and lb[5] == "", f"lbf has no target, got {lb}")
    growth = table(text, "train rware mix update ms", width=4)
    (packed,) = [v for k, v in growth.items() if "packed" in k]
    (padded,) = [v for k, v in growth.items() if "padded" in k]
    check(abs(float(packed[3])) < 0.05, f"packed flat in N_max, got {packed}")
    check(abs(float(padded[3]) - 1.0) < 0.05, f"padded linear in N_max, got {padded}")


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
    check_train()
    check_mixes()
    print("summarize_test: ok")


if __name__ == "__main__":
    main()
