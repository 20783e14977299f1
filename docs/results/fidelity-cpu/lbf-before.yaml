# Issue 16, item 10 (LBF): the defaults before this issue (run at the commit before it; see run.sh).
# MT Oryx and MT BC-Sable, 3 seeds, all 5 train tasks, evaluated on train and the 4 held-out test tasks.
# CPU scale (the lbf-task-diversity cpu overrides). Paper scale would be ~24 GPU-hours; this is CPU only.
name: fidelity-lbf-before
env: lbf
algorithms: [oryx, bc]
seeds: [0, 1, 2]
train_tasks: [8x8-2p-2f, 10x10-3p-3f, 15x15-3p-5f, 15x15-4p-5f, 16x16-5p-6f]
dataset: {rollouts: 12, quality: all}
collect: {episodes_per_rollout: 8, seed: 0}
model: {embed_dim: 32, heads: 4, blocks: 1}
train: {updates: 400, batch_size: 40, seq_len: 20, eval_every: 100, eval_episodes: 8}
eval: {episodes: 64, checkpoint: best, on: [train, test]}
resources: {train: gpu, eval: cpu, collect: cpu}
