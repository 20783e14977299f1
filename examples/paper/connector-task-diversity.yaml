# Task diversity on CONNECTOR (paper Fig. 'effect of increasing task diversity'):
# 1..10 training tasks, the three algorithms, 3 seeds, train and test rows.
# Paper scale: 90 train jobs x ~1.5 GPU-hour (A100/H100, embed 512,
# 60k updates, batch 480) = ~135 GPU-hours, plus CPU collect/eval jobs.
name: paper-connector-task-diversity
env: connector
algorithms: [oryx, cql, bc]
seeds: [0, 1, 2]
train_tasks:
  pool: [12x12x4a, 15x15x3a, 18x18x4a, 21x21x5a, 24x24x6a, 27x27x7a, 30x30x10a, 33x33x11a, 36x36x12a, 39x39x13a]
  counts: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
# test_tasks: the paper's test split (default)
dataset: {rollouts: 50, quality: all}   # 50 checkpoints of the learner (paper)
collect: {episodes_per_rollout: 160, steps_per_rollout: 204800}   # 160 x 1,280 steps per checkpoint: 10.24 M transitions per task
model: {embed_dim: 512, heads: 4, blocks: 1}
train: {updates: 60000, batch_size: 480, seq_len: 20, eval_every: 100, eval_episodes: 32}
eval: {episodes: 320, checkpoint: best, on: [train, test]}
resources: {train: gpu, eval: cpu, collect: cpu}
scales:
  # `mtctl submit FILE --scale cpu`: the same sweep sized for a 2-core machine
  # (docs/paper-experiments.md lists what each override changes).
  cpu:
    train.updates: 400
    train.batch_size: 80
    train.eval_every: 100
    train.eval_episodes: 8
    model.embed_dim: 32
    collect.episodes_per_rollout: 8
    collect.steps_per_rollout: 0
    dataset.rollouts: 12
    eval.episodes: 64
