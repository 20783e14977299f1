# Issue 16, item 10 (RWARE): the defaults before this issue (run at the commit before it; see run.sh).
# MT Oryx and MT BC-Sable, 3 seeds, all 8 train tasks, evaluated on train and the held-out test tasks.
# CPU scale (the rware-task-diversity cpu overrides). Paper scale would be ~24 GPU-hours; this is CPU only.
name: fidelity-rware-before
env: rware
algorithms: [oryx, bc]
seeds: [0, 1, 2]
train_tasks: [tiny-2ag, tiny-4ag, tiny-8ag, small-2ag, small-4ag, medium-2ag, medium-8ag, xlarge-8ag]
dataset: {rollouts: 12, quality: all}
collect: {episodes_per_rollout: 8, seed: 0}
model: {embed_dim: 32, heads: 4, blocks: 1}
train: {updates: 400, batch_size: 64, seq_len: 20, eval_every: 100, eval_episodes: 8}
eval: {episodes: 64, checkpoint: best, on: [train, test]}
resources: {train: gpu, eval: cpu, collect: cpu}
