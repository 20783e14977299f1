// File: envs/core/env.h
//
// The one simultaneous-move multi-agent interface shared by LBF, RWARE,
// Connector and SMAX. An Env owns one episode's state and its RNG; it writes
// observations, legal-action masks and rewards into caller-owned buffers and
// allocates nothing per step (all storage is sized at construction).
//
// Determinism: an Env seeded with (seed, instance) and driven by the same
// action sequence produces a bit-identical trajectory, including resets.
//
// Thread-safety: an Env is not thread-safe; distinct instances may be stepped
// from distinct threads concurrently (VecEnv does this).
#ifndef MTMARL_ENVS_CORE_ENV_H_
#define MTMARL_ENVS_CORE_ENV_H_

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/types/span.h"
#include "nlohmann/json.hpp"

namespace mtmarl::envs {

class Canvas;  // envs/core/canvas.h

// One block of a per-agent observation vector: `count` entities of `width`
// features each, e.g. LBF's food block (F entities x (row, col, level)).
// `pad` (size width) is the value an absent / unseen entity has, used to pad
// the block to the largest count over the tasks of one family.
struct ObsBlock {
  std::string
      name;       // "food", "self", "agents", "allies", "enemies", "features"
  int count = 1;  // entities in this block for this task
  int width = 0;  // features per entity
  std::vector<float> pad;  // width values for an absent entity
};

// Static facts of one task, computed from its config.
struct EnvSpec {
  std::string family;   // "lbf" | "rware" | "connector" | "smax"
  int num_agents = 0;   // N
  int obs_dim = 0;      // native per-agent observation width (no agent id)
  int num_actions = 0;  // A
  int time_limit =
      0;  // steps before truncation (or env-specific end, see spec)
  std::vector<ObsBlock>
      blocks;  // layout of the observation; widths*counts sum to obs_dim
};

// Result of one step (besides the observation/mask, read separately).
struct StepResult {
  float team_reward = 0.f;  // the reward the paper's return uses (docs/envs.md,
                            // 'API overview')
  bool terminated = false;  // the env's own end condition
  bool truncated = false;   // time limit reached (and not terminated)
};

// Per-episode counters reported by evaluation (zero where not applicable).
struct EpisodeInfo {
  int deliveries = 0;          // RWARE: shelves delivered
  int connections = 0;         // Connector: agents connected
  bool won = false;            // SMAX: all enemies dead, allies alive
  double percent_eaten = 0.0;  // LBF
};

class Env {
 public:
  virtual ~Env() = default;

  virtual const EnvSpec& spec() const = 0;

  // Re-seeds the env's RNG from (seed, instance). Does not reset.
  virtual void Seed(uint64_t seed, uint64_t instance) = 0;

  // Starts a new episode drawn from the task's generator using the env's RNG.
  virtual void Reset() = 0;

  // Advances one step with one action per agent. REQUIRES: actions.size() ==
  // num_agents, each in [0, num_actions). Masked (illegal) actions are applied
  // as the env's rules say (usually a no-op); they never crash.
  // `rewards` (size num_agents) receives the per-agent rewards.
  // After a terminated/truncated step the state stays terminal until Reset().
  virtual void Step(absl::Span<const int32_t> actions,
                    absl::Span<float> rewards, StepResult* result) = 0;

  // Writes [num_agents, obs_dim] row-major.
  virtual void WriteObservations(absl::Span<float> out) const = 0;
  // Writes [num_agents, num_actions] row-major, 1 = legal. Every agent always
  // has at least one legal action.
  virtual void WriteActionMasks(absl::Span<uint8_t> out) const = 0;

  virtual int step_count() const = 0;
  virtual EpisodeInfo episode_info() const = 0;

  // Scenario JSON (docs/scenario-json.md): the full state with its config.
  virtual nlohmann::json ToJson() const = 0;
  // Loads a state written by ToJson (or by hand). On error the env is
  // unchanged and the status names the field and the expected value.
  virtual absl::Status FromJson(const nlohmann::json& scenario) = 0;

  // ASCII rendering of the current state.
  virtual std::string Render() const = 0;

  // Optional raster frame for animations (`mtenv render --gif`): resize
  // `canvas` and paint cells as colored squares (envs/core/canvas.h). Return
  // false (the default) to let the caller use the generic fallback, which
  // draws Render()'s characters as squares (DrawTextFrame).
  virtual bool DrawFrame(Canvas* canvas) const { return false; }

  virtual std::unique_ptr<Env> Clone() const = 0;
};

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_CORE_ENV_H_
