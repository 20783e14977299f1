// File: worker/data/batch.h
//
// One training batch as the sampler produces it and the trainer consumes it:
// B sequences of T consecutive steps of one env family, agents padded to the
// family's N_max. Contiguous row-major buffers, ready to wrap as tensors with
// torch::from_blob without copies. A Batch owns its buffers; the sampler
// reuses Batch objects (Resize keeps capacity) to avoid per-update allocation.
#ifndef MTMARL_WORKER_DATA_BATCH_H_
#define MTMARL_WORKER_DATA_BATCH_H_

#include <cstdint>
#include <vector>

namespace mtmarl::data {

struct Batch {
  int batch_size = 0;   // B
  int seq_len = 0;      // T
  int num_agents = 0;   // N = N_max of the family layout
  int obs_width = 0;    // O, padded, including the agent-id block when enabled
  int num_actions = 0;  // A = max actions of the family

  std::vector<float> obs;           // [B, T, N, O]
  std::vector<int32_t> actions;     // [B, T, N]   dataset action; 0 for absent agents
  std::vector<uint8_t> legal;       // [B, T, N, A] 1 = legal; absent agents: only action 0
  std::vector<float> rewards;       // [B, T, N]   team reward of step t, replicated per agent
  // Episode ends of the transition taken at step t (raw, not shifted):
  std::vector<uint8_t> terminated;  // [B, T]  env end condition at step t
  std::vector<uint8_t> truncated;   // [B, T]  time limit at step t (and not terminated)
  std::vector<uint8_t> agent_mask;  // [B, T, N]   1 = real agent, 0 = padding
  std::vector<int32_t> task_index;  // [B]   index of the sequence's task in the sampler's task list
  std::vector<int32_t> num_valid_agents;  // [B] real agents of that task
  // [B] first dataset row (time step) of each window, for provenance/tests.
  std::vector<int64_t> start_row;

  void Resize(int b, int t, int n, int o, int a) {
    batch_size = b, seq_len = t, num_agents = n, obs_width = o, num_actions = a;
    const size_t btn = static_cast<size_t>(b) * t * n;
    obs.resize(btn * o);
    actions.resize(btn);
    legal.resize(btn * a);
    rewards.resize(btn);
    terminated.resize(static_cast<size_t>(b) * t);
    truncated.resize(static_cast<size_t>(b) * t);
    agent_mask.resize(btn);
    task_index.resize(b);
    num_valid_agents.resize(b);
    start_row.resize(b);
  }
};

}  // namespace mtmarl::data

#endif  // MTMARL_WORKER_DATA_BATCH_H_
