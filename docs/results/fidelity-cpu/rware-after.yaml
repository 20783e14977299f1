# Issue 16, item 10 (RWARE): this issue's defaults, and each of items 2, 4 and 5 changed alone.
# MT Oryx and MT BC-Sable, 3 seeds, all 8 train tasks, evaluated on train and the held-out test tasks.
# CPU scale (the rware-task-diversity cpu overrides). Paper scale would be ~24 GPU-hours; this is CPU only.
name: fidelity-rware-after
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
list:
  - {ablations.zero_token_after_pad: false, ablations.agent_id: false, ablations.obs_standardisation: false}  # defaults
  - {ablations.zero_token_after_pad: true, ablations.agent_id: false, ablations.obs_standardisation: false}   # item 2 undone
  - {ablations.zero_token_after_pad: false, ablations.agent_id: true, ablations.obs_standardisation: false}   # item 4 undone
  - {ablations.zero_token_after_pad: false, ablations.agent_id: false, ablations.obs_standardisation: true}   # item 5 on
