// File: envs/core/vec_env.h
//
// VecEnv steps B env instances together, with auto-reset, optionally over a
// thread pool, writing straight into caller-owned batch buffers in the padded
// family layout [B, N_max, ...] that the sampler and evaluator use. Instances
// may be of different tasks of one family (e.g. the evaluator runs every test
// task's episodes in one VecEnv).
//
// Auto-reset: after a step where instance b ended (terminated or truncated),
// the returned flags say so and the observation written is the first one of
// the next episode; `rewards`/`team_rewards` are those of the final step.
//
// Seeding: instance b's env is created by task.make_env(seed, first_instance
// + b); ResetAll() re-seeds every env with that pair before resetting, so a
// VecEnv's trajectories depend only on (config, tasks, actions), never on the
// number of threads or on how often ResetAll was called before.
//
// Threads: with num_threads = K > 1, K-1 persistent worker threads plus the
// caller each step one fixed contiguous slice of the instances (slices are
// balanced by agent count, and stay the same from step to step so each
// instance's state stays in one core's cache); a thread done with its slice
// steals chunks from the back of the others' (so a descheduled worker delays
// a step by at most one chunk, and under a steady speed difference the same
// last instances move to the faster core). Step() returns when all slices
// are done. The hand-off is an atomic generation counter: a waiting thread
// spins for up to `spin_microseconds`, then blocks on a condition variable,
// so a step of a few microseconds costs no system calls while the caller
// keeps stepping, and idle workers burn no CPU. Nothing is allocated per
// step (native scratch rows, where an env needs them, are sized in Create).
//
// Writes: an env implementing PaddedObservationWriter
// (envs/core/vec_env_writer.h) writes its rows straight into `obs`; masks
// and rewards are written straight into `masks` / `rewards` where the
// task's action count equals the layout's. Other envs go through native
// scratch rows and FamilyLayout's copies. The bytes written are the same.
//
// Actions: entries of absent agents are ignored; an out-of-range action of a
// real agent (e.g. a padded action index) is replaced by action 0.
//
// Thread-safety: one caller at a time; internally parallel across instances.
#ifndef MTMARL_ENVS_CORE_VEC_ENV_H_
#define MTMARL_ENVS_CORE_VEC_ENV_H_

#include <cstdint>
#include <memory>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/types/span.h"
#include "envs/core/env.h"
#include "envs/core/family_layout.h"
#include "envs/core/task.h"

namespace mtmarl::envs {

struct VecEnvConfig {
  uint64_t seed = 0;  // instance b is seeded with (seed, first_instance + b)
  uint64_t first_instance = 0;
  int num_threads = 1;  // 1 = step in the calling thread
  bool auto_reset =
      true;  // false: finished instances stay terminal until ResetInstance
  // true: the caller passes the same buffers to every call and never writes
  // into them (the usual sampler/evaluator loop). Step then rewrites only the
  // real agents' native observation features, native mask entries and
  // rewards; the padding (agent ids, pad values, padded actions, absent agent
  // rows), constant per instance, is written by ResetAll / ResetInstance and
  // whenever Step sees buffers other than the previous call's. For a task far
  // smaller than its family's largest (RWARE pads to 32 agents, Connector to
  // 45) this removes most of the bytes written per step.
  bool buffers_persist = false;
  // num_threads > 1: how long a thread waiting for the next step (worker) or
  // for the other slices (caller) spins before it blocks. 0 = block at once.
  int spin_microseconds = 50;
};

// Caller-owned buffers for one batch step; sizes in the family layout.
struct VecStepBuffers {
  absl::Span<float> obs;      // [B, N_max, obs_width]
  absl::Span<uint8_t> masks;  // [B, N_max, max_actions]
  absl::Span<float>
      rewards;  // [B, N_max] per-agent rewards (0 for absent agents)
  absl::Span<float> team_rewards;  // [B]
  absl::Span<uint8_t> terminated;  // [B]
  absl::Span<uint8_t> truncated;   // [B]
};

class VecEnv {
 public:
  // `instance_tasks[b]` is the task of instance b; all must be in `layout`.
  static absl::StatusOr<std::unique_ptr<VecEnv>> Create(
      const FamilyLayout& layout, std::vector<const Task*> instance_tasks,
      const VecEnvConfig& config);
  ~VecEnv();
  VecEnv(const VecEnv&) = delete;
  VecEnv& operator=(const VecEnv&) = delete;

  int batch_size() const;
  const FamilyLayout& layout() const;
  const Task& task(int b) const;
  Env& env(int b);
  const Env& env(int b) const;

  // Resets every instance and writes the first observations and masks
  // (other fields of `out` are zeroed).
  void ResetAll(const VecStepBuffers& out);
  // Steps all instances. `actions` is [B, N_max]; entries of absent agents are
  // ignored.
  void Step(absl::Span<const int32_t> actions, const VecStepBuffers& out);
  // Resets one instance (without re-seeding) and writes its slice of `out`
  // (obs/masks; rewards, team reward and flags zeroed). For auto_reset =
  // false, or to abandon an episode.
  void ResetInstance(int b, const VecStepBuffers& out);
  // Episode counters of instance b's last finished episode.
  EpisodeInfo last_episode_info(int b) const;
  // Return (sum of team rewards) and length of instance b's last finished
  // episode; 0 before the first one finished.
  double last_episode_return(int b) const;
  int last_episode_length(int b) const;
  // Number of episodes instance b has finished since Create/ResetAll.
  int64_t episodes_finished(int b) const;

 private:
  VecEnv() = default;
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_CORE_VEC_ENV_H_
