# Single-task vs multi-task on SMAX (the headline MT/ST ratio, paper Fig. 1):
# 1 task vs all 5, the three algorithms, 3 seeds.
# Paper scale: 18 train jobs x ~1.5 GPU-hour (A100/H100, embed 512,
# 60k updates, batch 480) = ~27 GPU-hours, plus CPU collect/eval jobs.
name: paper-smax-st-vs-mt
env: smax
algorithms: [oryx, cql, bc]
seeds: [0, 1, 2]
train_tasks:
  pool: [3m, 6m, 5m_vs_6m, 10m, 7m_vs_8m]
  counts: [1, 5]
dataset: {rollouts: 122, quality: all}
collect: {episodes_per_rollout: 128, steps_per_rollout: 405738}   # 122 x 405,738 = 49.5 M transitions per task (paper)
model: {embed_dim: 512, heads: 4, blocks: 1}
train: {updates: 60000, batch_size: 480, seq_len: 20, eval_every: 100, eval_episodes: 32}
eval: {episodes: 320, checkpoint: best, on: [train, test]}
scales:
  # `mtctl submit FILE --scale cpu`: the same sweep sized for a 2-core machine
  # (docs/paper-experiments.md lists what each override changes).
  cpu:
    train.updates: 400
    train.batch_size: 40
    train.eval_every: 100
    train.eval_episodes: 8
    model.embed_dim: 32
    collect.episodes_per_rollout: 8
    collect.steps_per_rollout: 0
    dataset.rollouts: 12
    eval.episodes: 64
