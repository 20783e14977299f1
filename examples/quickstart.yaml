# The README's main command (deploy/quickstart.sh) runs this sweep on the
# local cluster: a CPU-sized version of the paper's task-diversity experiment
# on Level-Based Foraging. Single-task (the first pool task) versus
# multi-task (all five LBF training tasks), two algorithms (MT Oryx and MT BC
# on the Sable backbone), three seeds, a small model and short training; then
# the full absolute metric: the best checkpoint, 320 episodes on each of the
# four held-out LBF test tasks (and on the cell's training tasks).
#
# 5 collect + 12 train + 12 eval jobs. Budget: <= 15 minutes on 2 cores after
# the build. Measured on a shared, heavily loaded 2-core machine: a collect job
# ~3 s, an eval job (5 tasks x 320 episodes) ~7 s, training ~4 updates/s with
# the previous 300-update setting (~2 min per train job, 12 run one after the
# other on the gpu worker), hence 150 updates here; docs/local-cluster.md.
# Scale it up by editing the numbers: `mtctl submit --dry-run` shows the
# expansion before anything runs.
name: quickstart-lbf
description: LBF task diversity, ST vs MT, Oryx vs BC, small Sable, 3 seeds
env: lbf
algorithms: [oryx, bc]
seeds: [0, 1, 2]
train_tasks:
  pool: [8x8-2p-2f, 10x10-3p-3f, 15x15-3p-5f, 15x15-4p-5f, 16x16-5p-6f]
  counts: [1, 5]            # ST = the first task; MT = all five
test_tasks: [12x12-4p-5f, 14x14-3p-3f, 17x17-6p-8f, 17x17-8p-10f]
dataset: {rollouts: 12, quality: all}   # 12 "checkpoints" of an improving policy
collect: {episodes_per_rollout: 4, seed: 0}
model: {embed_dim: 32, heads: 2, blocks: 1}
train: {updates: 150, batch_size: 32, seq_len: 20, eval_every: 50, eval_episodes: 8,
        checkpoint_every: 50, lr: 1.0e-3}
eval: {episodes: 320, checkpoint: best, on: [train, test]}
resources: {train: gpu, eval: cpu, collect: cpu}   # a local gpu worker trains on CPU when no GPU
