// File: envs/core/family_layout.h
//
// One observation width and one action space for every task of a family, so a
// single model trains on all of them (docs/envs.md, 'Padding: `FamilyLayout`
// and `VecEnv`'). Built from the tasks' ObsBlock lists: each block is padded to
// its largest count over the tasks with the block's own "absent" value; actions
// are padded to the largest action count (padded actions are illegal); agents
// to the largest team N_max. Optionally a one-hot agent id of size N_max is
// prepended to each row. Immutable after Create; thread-safe.
#ifndef MTMARL_ENVS_CORE_FAMILY_LAYOUT_H_
#define MTMARL_ENVS_CORE_FAMILY_LAYOUT_H_

#include <cstdint>
#include <vector>

#include "absl/status/statusor.h"
#include "absl/types/span.h"
#include "envs/core/task.h"

namespace mtmarl::envs {

class FamilyLayout {
 public:
  // REQUIRES nothing; INVALID_ARGUMENT if `tasks` is empty, mixes families,
  // lists a task twice, or their block lists disagree in names/widths/pads, or
  // a task's blocks do not cover its obs_dim.
  static absl::StatusOr<FamilyLayout> Create(
      absl::Span<const Task* const> tasks, bool with_agent_id = true);

  int max_agents() const { return max_agents_; }
  int max_actions() const { return max_actions_; }
  // Padded per-agent row width, including the agent id block when enabled.
  int obs_width() const { return obs_width_; }
  bool with_agent_id() const { return with_agent_id_; }
  const std::vector<const Task*>& tasks() const { return tasks_; }
  // Index of `task` in tasks(), or -1.
  int IndexOf(const Task* task) const;

  // Pads one agent's native observation row of task `task_index` into `out`
  // (obs_width floats). `agent` selects the id one-hot.
  void PadObservation(int task_index, int agent, absl::Span<const float> native,
                      absl::Span<float> out) const;
  // Pads all agents: native [N, obs_dim] -> padded [max_agents, obs_width];
  // rows >= N are all zero (an absent agent, docs/envs.md,
  // 'Padding: `FamilyLayout` and `VecEnv`').
  void PadObservations(int task_index, absl::Span<const float> native,
                       absl::Span<float> out) const;
  // Pads masks: native [N, A] -> [max_agents, max_actions]; padded actions
  // are 0; absent agents allow only action 0.
  void PadActionMasks(int task_index, absl::Span<const uint8_t> native,
                      absl::Span<uint8_t> out) const;

  // Incremental forms for buffers that already hold this task's padded
  // layout (written by PadObservations / PadActionMasks before and not
  // touched since): rewrite only the real agents' native features / native
  // actions; agent ids, pad values, padded actions and absent rows are
  // constant per task and stay as they are.
  void CopyNativeObservations(int task_index, absl::Span<const float> native,
                              absl::Span<float> out) const;
  void CopyNativeActionMasks(int task_index, absl::Span<const uint8_t> native,
                             absl::Span<uint8_t> out) const;

  // The constant part only, for callers that write the native features /
  // actions themselves (an env implementing PaddedObservationWriter,
  // envs/core/vec_env_writer.h): PadObservations with every native feature
  // left 0, PadActionMasks with every native action entry left 0. Writing the
  // native data afterwards gives exactly PadObservations / PadActionMasks.
  void WriteObservationPadding(int task_index, absl::Span<float> out) const;
  void WriteActionMaskPadding(int task_index, absl::Span<uint8_t> out) const;

  // Offset in a padded row of the first entity of each observation block
  // (EnvSpec::blocks order): the agent id width plus the padded sizes of the
  // blocks before it. The same for every task of the layout.
  const std::vector<int>& block_offsets() const { return block_offsets_; }

 private:
  // A contiguous run of native features copied into a padded row (adjacent
  // blocks without padding between them are merged into one run).
  struct Run {
    int src_offset, dst_offset, length;
  };
  std::vector<const Task*> tasks_;
  std::vector<std::vector<Run>> runs_;  // per task
  // Per task, one padded row with the pad values in place and zeros
  // elsewhere (agent id block included); each real row starts as a copy.
  std::vector<std::vector<float>> row_template_;
  std::vector<int> block_max_count_;
  std::vector<int> block_offsets_;
  int max_agents_ = 0;
  int max_actions_ = 0;
  int obs_width_ = 0;
  bool with_agent_id_ = true;
};

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_CORE_FAMILY_LAYOUT_H_
