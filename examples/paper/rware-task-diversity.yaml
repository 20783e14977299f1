# Task diversity on RWARE (paper Fig. 'effect of increasing task diversity'):
# 1..8 training tasks, the three algorithms, 3 seeds, train and test rows.
# Paper scale: 72 train jobs x ~2 GPU-hour (A100/H100, embed 512,
# 60k updates, batch 480) = ~144 GPU-hours, plus CPU collect/eval jobs.
name: paper-rware-task-diversity
env: rware
algorithms: [oryx, cql, bc]
seeds: [0, 1, 2]
train_tasks:
  pool: [tiny-2ag, tiny-4ag, tiny-8ag, small-2ag, small-4ag, medium-2ag, medium-8ag, xlarge-8ag]
  counts: [1, 2, 3, 4, 5, 6, 7, 8]
# test_tasks: the paper's test split (default)
dataset: {rollouts: 122, quality: all}
collect: {episodes_per_rollout: 128}   # one evaluation: 122 rollouts = 15,616 episodes per task (paper table)
model: {embed_dim: 512, heads: 4, blocks: 1}
train: {updates: 60000, batch_size: 480, seq_len: 20, eval_every: 100, eval_episodes: 32}
eval: {episodes: 320, checkpoint: best, on: [train, test]}
resources: {train: gpu, eval: cpu, collect: cpu}
scales:
  # `mtctl submit FILE --scale cpu`: the same sweep sized for a 2-core machine
  # (docs/paper-experiments.md lists what each override changes).
  cpu:
    train.updates: 400
    train.batch_size: 64
    train.eval_every: 100
    train.eval_episodes: 8
    model.embed_dim: 32
    collect.episodes_per_rollout: 8
    dataset.rollouts: 12
    eval.episodes: 64
