// File: envs/lbf/lbf.h
//
// Level-Based Foraging, a C++ port of Jumanji's LevelBasedForaging-v0 with the
// VectorObserver Mava uses (docs/envs.md, 'LBF (`envs/lbf/`)'). An LbfEnv owns
// one episode's state (agents and foods as entity lists, no grid array besides
// an occupancy cache), its config and its Rng; all buffers are sized at
// construction so Step/Reset/Write* never allocate (FromJson/SetState may, when
// sizes change).
//
// Coordinates are (row, col), row 0 at the top. Actions: 0 NOOP, 1 UP, 2 DOWN,
// 3 LEFT, 4 RIGHT, 5 LOAD. The mask is not enforced: an illegal move fails
// and LOAD without adjacent food just sets the loading flag.
//
// Per-agent rewards are Jumanji's individual r_i (docs/envs.md, 'LBF
// (`envs/lbf/`)'); the team reward (StepResult::team_reward) is their sum,
// which Mava repeats to every agent. terminated = all foods eaten; truncated =
// step_count >= time_limit and not terminated.
//
// Thread-safety: not thread-safe; distinct instances are independent.
#ifndef MTMARL_ENVS_LBF_LBF_H_
#define MTMARL_ENVS_LBF_LBF_H_

#include <array>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "common/rng.h"
#include "envs/core/env.h"
#include "envs/core/vec_env_writer.h"
#include "nlohmann/json.hpp"

namespace mtmarl::envs::lbf {

// Every LBF parameter. Defaults are Jumanji's / Mava's (docs/envs.md, 'LBF
// (`envs/lbf/`)').
struct LbfConfig {
  int grid_size = 8;        // G: side of the square grid
  int num_agents = 2;       // P
  int num_food = 2;         // F
  int fov = 2;              // Chebyshev view radius; 2 => 5x5 view (paper B.1)
  int max_agent_level = 2;  // Lmax: agent levels are uniform in {1..Lmax}
  bool force_coop = false;  // every food gets the maximal level Lf_max
  int time_limit = 100;     // T: truncation when step_count >= T
  bool normalize_reward =
      true;              // divide by S_f * L_tot (episode return in [0, 1])
  double penalty = 0.0;  // subtracted from every agent on a failed load (off)
  // Jumanji's GridObserver instead of the VectorObserver: each agent sees
  // three (2 fov + 1)^2 channels (agent levels, food levels, access), see
  // docs/scenario-json.md, 'Grid observation'. Off for every paper task.
  bool grid_observation = false;
};

// Structural checks every state needs (sizes >= 1, fov in [1, G], G*G >=
// P + F, T >= 1, penalty >= 0).
absl::Status ValidateLbfConfig(const LbfConfig& config);
// Jumanji RandomGenerator constructor checks: G >= 5, 1 <= fov <= G,
// Lmax >= 2, (G-2)^2 - P > 5F. Required for tasks (Reset draws from the
// generator); hand-placed scenarios need only ValidateLbfConfig.
absl::Status CheckLbfGenerator(const LbfConfig& config);

nlohmann::json LbfConfigToJson(const LbfConfig& config);
// Reads a config object at path `where`; absent keys keep their defaults.
absl::StatusOr<LbfConfig> LbfConfigFromJson(
    const nlohmann::json& j, const std::string& where = "config");

enum LbfAction : int32_t {
  kNoop = 0,
  kUp = 1,
  kDown = 2,
  kLeft = 3,
  kRight = 4,
  kLoad = 5
};
inline constexpr int kLbfNumActions = 6;
// Row and column change of each action (NOOP and LOAD stay in place).
inline constexpr int kLbfActionRowDelta[kLbfNumActions] = {0, -1, 1, 0, 0, 0};
inline constexpr int kLbfActionColDelta[kLbfNumActions] = {0, 0, 0, -1, 1, 0};

struct LbfAgent {
  int row = 0, col = 0;
  int level = 1;
  bool loading = false;
};

struct LbfFood {
  int row = 0, col = 0;
  int level = 1;
  bool eaten = false;
};

class LbfEnv : public Env, public PaddedObservationWriter {
 public:
  // Checks the config (both checks above), seeds with (seed, instance) and
  // resets.
  static absl::StatusOr<std::unique_ptr<LbfEnv>> Create(const LbfConfig& config,
                                                        uint64_t seed = 0,
                                                        uint64_t instance = 0);
  // An env holding the state of a scenario JSON (see FromJson).
  static absl::StatusOr<std::unique_ptr<LbfEnv>> CreateFromScenario(
      const nlohmann::json& scenario);

  // Env interface.
  const EnvSpec& spec() const override { return spec_; }
  void Seed(uint64_t seed, uint64_t instance) override {
    rng_.Seed(seed, instance);
  }
  // Draws a new episode (docs/envs.md, 'LBF (`envs/lbf/`)'). RNG draws, in
  // order: food cells, agent cells (partial Fisher-Yates over food-free cells),
  // agent levels, food levels (none with force_coop).
  void Reset() override;
  void Step(absl::Span<const int32_t> actions, absl::Span<float> rewards,
            StepResult* result) override;
  void WriteObservations(absl::Span<float> out) const override;
  void WriteActionMasks(absl::Span<uint8_t> out) const override;
  // PaddedObservationWriter: the same rows, blocks food / self / agents at
  // block_offsets[0..2].
  void WritePaddedObservations(float* out, size_t row_stride,
                               const int* block_offsets) const override;
  int step_count() const override { return step_count_; }
  EpisodeInfo episode_info() const override;
  // {"family": "lbf", "task"?, "config": {...}, "state": {"step_count",
  //  "agents": [{row, col, level, loading}], "foods": [{row, col, level,
  //  eaten}]}, "rng": "<Rng state>"} (docs/scenario-json.md).
  nlohmann::json ToJson() const override;
  // Accepts the ToJson format; "task", "rng", config keys, "loading" and
  // "eaten" are optional. The config may differ from the current one (sizes
  // follow it). Validates bounds, levels, overlaps; on error nothing changes.
  absl::Status FromJson(const nlohmann::json& scenario) override;
  std::string Render() const override;
  bool DrawFrame(Canvas* canvas) const override;
  std::unique_ptr<Env> Clone() const override {
    return std::make_unique<LbfEnv>(*this);
  }

  // State access (the expert reads it; tests hand-place states with SetState).
  const LbfConfig& config() const { return config_; }
  const std::vector<LbfAgent>& agents() const { return agents_; }
  const std::vector<LbfFood>& foods() const { return foods_; }
  bool done() const { return done_; }
  // Replaces the state; sizes must match the config. Same checks as FromJson.
  absl::Status SetState(const std::vector<LbfAgent>& agents,
                        const std::vector<LbfFood>& foods, int step_count);
  // Task name written to / read from the scenario's "task" field.
  void set_task_name(std::string name) { task_name_ = std::move(name); }
  const std::string& task_name() const { return task_name_; }

  // The ObsBlock list of a config: food (F x 3), self (1 x 3), agents
  // (P-1 x 3), all padded with (-1, -1, 0); with grid_observation one block
  // "grid" (1 x 3 S^2, S = 2 fov + 1) padded with an all-outside view.
  static std::vector<ObsBlock> Blocks(const LbfConfig& config);
  static EnvSpec MakeSpec(const LbfConfig& config);

  LbfEnv() = default;  // use Create; public for std::make_unique in Clone

 private:
  void Resize();
  void RebuildCaches();  // occupancy grid, total food level, done flags
  // Index of cell (r, c) in the bordered grid occ_ ((G+2) x (G+2)).
  int Idx(int r, int c) const {
    return (r + 1) * (config_.grid_size + 2) + c + 1;
  }
  // occ_ = 0 inside, 3 on the border ring (no agents or foods).
  void ClearOccupancy();
  // Grid observation of agent i (3 S^2 floats, channel-major) into `out`.
  void WriteGridObservation(int i, float* out) const;

  LbfConfig config_;
  EnvSpec spec_;
  Rng rng_;
  std::string task_name_;
  std::vector<LbfAgent> agents_;
  std::vector<LbfFood> foods_;
  int step_count_ = 0;
  bool done_ = false;
  bool terminated_ = false;
  bool truncated_ = false;
  int total_food_level_ = 0;
  // occ_[Idx(r, c)]: 0 empty, 1 agent, 2 uneaten food, 3 outside the grid
  // (a one-cell border ring, so neighbour lookups need no bounds checks).
  std::vector<uint8_t> occ_;
  // Flat offset in occ_ of each action's move (width = grid_size + 2).
  std::array<int, 6> delta_{};
  // Scratch for Step/Reset.
  std::vector<int> target_;     // [P] flat target cell
  std::vector<uint8_t> clash_;  // [P] 1 = proposes a valid move this step
  std::vector<uint8_t>
      claim_;  // [G*G] movers per target cell (0 between steps)
  // [(G+2)^2] index + 1 of the loading agent on a cell, during Step's
  // eating phase only (0 between steps).
  std::vector<int32_t> loader_at_;
  std::vector<int> cells_;          // [G*G] candidate cells for the generator
  std::vector<uint8_t> avail_;      // [G*G] generator food mask
  std::vector<int> levels_;         // [P] sorted agent levels
  std::vector<double> reward_acc_;  // [P]
  // Observation scratch, struct of arrays: foods (eaten ones at a far-away
  // row, so never visible) then agents; filled by each observation write.
  mutable std::vector<int32_t> ent_row_, ent_col_, ent_level_;  // [F + P]
};

}  // namespace mtmarl::envs::lbf

#endif  // MTMARL_ENVS_LBF_LBF_H_
