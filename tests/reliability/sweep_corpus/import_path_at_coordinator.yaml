# expect: is a path on the submitting machine
name: corpus
env: lbf
algorithms: [oryx, bc]
seeds: [0, 1]
train_tasks:
  pool: [8x8-2p-2f, 10x10-3p-3f]
  counts: [1, 2]
dataset: {rollouts: 12, import: {8x8-2p-2f: /data/ds}}
model: {embed_dim: 32, heads: 4, blocks: 1}
train: {updates: 100, batch_size: 32, seq_len: 20, eval_every: 50, eval_episodes: 8}
eval: {episodes: 64, checkpoint: best, on: [train, test]}
