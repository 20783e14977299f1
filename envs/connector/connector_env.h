// File: envs/connector/connector_env.h
//
// ConnectorEnv: the C++ version of Jumanji's `Connector` with og-marl's
// `VectorConnectorWrapper` observation (docs/envs-connector.md, 'Behaviour'). N
// agents route wires from their heads to their targets on a G x G grid; every
// move leaves a permanent trail. Per-agent DenseRewardFn rewards (+1 on
// connection, -0.03 per step while unconnected); the team reward is their mean
// (docs/envs-connector.md, 'Behaviour').
//
// Owns: the episode state (padded grid, agents, masks, cached float planes for
// the observation), its RNG, and the generator's walk solution of the current
// episode. Every buffer is sized at construction: Step, WriteObservations and
// WriteActionMasks allocate nothing. Reset allocates nothing either.
//
// Thread-safety: not thread-safe; distinct instances are independent.
#ifndef MTMARL_ENVS_CONNECTOR_CONNECTOR_ENV_H_
#define MTMARL_ENVS_CONNECTOR_CONNECTOR_ENV_H_

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/types/span.h"
#include "common/rng.h"
#include "envs/core/env.h"
#include "envs/core/vec_env_writer.h"
#include "nlohmann/json.hpp"

namespace mtmarl::envs {

// Every parameter of one Connector task. Defaults are Jumanji's Connector
// defaults except the time limit, which follows this project's T = G²
// (docs/envs-connector.md, 'Config').
struct ConnectorConfig {
  int grid_size = 10;   // G: the grid is G x G. 3 <= G <= 128.
  int num_agents = 10;  // N: 1 <= N <= 84 and 4N <= G².
  // Steps before the episode ends; 0 means G² (docs/envs-connector.md,
  // 'Config', every paper task).
  int time_limit = 0;
  // Chebyshev radius of the observation window: (2 fov + 1)² cells per plane.
  // 2 (5x5) for every paper task (og-marl VectorConnectorWrapper); 1..8.
  int fov = 2;
  float connected_reward = 1.0f;   // DenseRewardFn: paid on the connecting step
  float timestep_reward = -0.03f;  // DenseRewardFn: paid while not connected

  int EffectiveTimeLimit() const {
    return time_limit > 0 ? time_limit : grid_size * grid_size;
  }
  // Per-agent observation width: 4 + 2 (2 fov + 1)² (54 for fov 2).
  int ObsDim() const { return 4 + 2 * (2 * fov + 1) * (2 * fov + 1); }

  // INVALID_ARGUMENT naming the offending field and its allowed range.
  absl::Status Validate() const;
  nlohmann::json ToJson() const;
  // Missing fields keep their defaults; unknown fields are an error.
  static absl::StatusOr<ConnectorConfig> FromJson(const nlohmann::json& json);
};

// Cell values of the Jumanji encoding (docs/envs-connector.md, 'Behaviour').
inline constexpr int kConnectorEmpty = 0;
inline int ConnectorPathValue(int agent) { return 1 + 3 * agent; }
inline int ConnectorHeadValue(int agent) { return 2 + 3 * agent; }
inline int ConnectorTargetValue(int agent) { return 3 + 3 * agent; }

// Actions (docs/envs-connector.md, 'Behaviour'): the order differs from LBF.
enum ConnectorAction : int32_t {
  kConnectorNoop = 0,
  kConnectorUp = 1,
  kConnectorRight = 2,
  kConnectorDown = 3,
  kConnectorLeft = 4,
};
inline constexpr int kConnectorNumActions = 5;

// DenseRewardFn (docs/envs-connector.md, 'Behaviour'): per agent
// r_k = connected_reward [!before_k && after_k] + timestep_reward [!before_k].
inline void ConnectorDenseReward(const ConnectorConfig& config,
                                 absl::Span<const uint8_t> connected_before,
                                 absl::Span<const uint8_t> connected_after,
                                 absl::Span<float> rewards) {
  for (size_t k = 0; k < rewards.size(); ++k) {
    const bool before = connected_before[k] != 0;
    const bool after = connected_after[k] != 0;
    rewards[k] = (!before && after ? config.connected_reward : 0.f) +
                 (!before ? config.timestep_reward : 0.f);
  }
}

class ConnectorEnv : public Env, public PaddedObservationWriter {
 public:
  // A (row, col) cell, row 0 at the top.
  struct Cell {
    int row = 0;
    int col = 0;
    bool operator==(const Cell& o) const {
      return row == o.row && col == o.col;
    }
    bool operator!=(const Cell& o) const { return !(*this == o); }
  };

  // INVALID_ARGUMENT if the config is invalid. The env is seeded with (0, 0)
  // and already Reset().
  static absl::StatusOr<std::unique_ptr<ConnectorEnv>> Create(
      const ConnectorConfig& config);
  // Creates an env from a scenario JSON (config + state), see
  // docs/scenario-json-connector.md.
  static absl::StatusOr<std::unique_ptr<ConnectorEnv>> CreateFromJson(
      const nlohmann::json& scenario);

  // Env interface.
  const EnvSpec& spec() const override { return spec_; }
  void Seed(uint64_t seed, uint64_t instance) override;
  void Reset() override;
  void Step(absl::Span<const int32_t> actions, absl::Span<float> rewards,
            StepResult* result) override;
  void WriteObservations(absl::Span<float> out) const override;
  // PaddedObservationWriter: the same rows, the one block at
  // block_offsets[0].
  void WritePaddedObservations(float* out, size_t row_stride,
                               const int* block_offsets) const override;
  void WriteActionMasks(absl::Span<uint8_t> out) const override;
  int step_count() const override { return step_count_; }
  EpisodeInfo episode_info() const override;
  nlohmann::json ToJson() const override;
  // Accepts a scenario of any valid config (the env is resized to it; this
  // may allocate). On error the env is unchanged.
  absl::Status FromJson(const nlohmann::json& scenario) override;
  std::string Render() const override;
  std::unique_ptr<Env> Clone() const override;

  // Connector-specific read access (tests, the expert, tools).
  const ConnectorConfig& config() const { return config_; }
  int grid_size() const { return g_; }
  int num_agents() const { return n_; }
  // Jumanji cell value at (row, col); REQUIRES in bounds.
  int cell(int row, int col) const { return grid_[Index(row, col)]; }
  Cell position(int agent) const { return ToCell(pos_[agent]); }
  Cell target(int agent) const { return ToCell(target_[agent]); }
  Cell start(int agent) const { return ToCell(start_[agent]); }
  bool connected(int agent) const { return pos_[agent] == target_[agent]; }
  // done_k = connected or no valid move (docs/envs-connector.md, 'Behaviour').
  bool agent_done(int agent) const { return done_[agent] != 0; }
  // True once the episode ended (terminated or truncated) until Reset().
  bool terminal() const { return terminal_; }
  bool truncated() const { return truncated_; }
  // Upstream per-agent discount of the last transition (docs/envs-connector.md,
  // 'Behaviour'): at LAST all 0; otherwise 1 - done_k. After Reset/FromJson:
  // all 1.
  void WriteDiscounts(absl::Span<float> out) const;
  // Upstream extras: num_connections, ratio_connections, total_path_length
  // (PATH cells + N).
  int num_connections() const;
  double ratio_connections() const {
    return static_cast<double>(num_connections()) / n_;
  }
  int total_path_length() const;

  // The generator's walk from start to target of `agent` (both included), a
  // vertex-disjoint solution of the episode as drawn by Reset(). Empty when
  // the state did not come from Reset() (FromJson).
  std::vector<Cell> GeneratorSolution(int agent) const;

  // Padded-grid geometry, for the expert's fast searches: flat index of a cell
  // in a (G + 2 pad)² array; out-of-grid border cells hold kOutside.
  static constexpr uint8_t kOutside = 255;
  int padded_width() const { return pw_; }
  int Index(int row, int col) const {
    return (row + pad_) * pw_ + (col + pad_);
  }
  Cell ToCell(int index) const {
    return {index / pw_ - pad_, index % pw_ - pad_};
  }
  const std::vector<uint8_t>& padded_grid() const { return grid_; }
  int head_index(int agent) const { return pos_[agent]; }
  int target_index(int agent) const { return target_[agent]; }
  // Flat-index offset of each action (NOOP, UP, RIGHT, DOWN, LEFT).
  int move_offset(int action) const { return offsets_[action]; }
  // Valid move of `agent` into padded cell `index` (docs/envs-connector.md,
  // 'Behaviour').
  bool CanEnter(int agent, int index) const {
    const uint8_t v = grid_[index];
    return (v == kConnectorEmpty || v == ConnectorTargetValue(agent)) &&
           !connected(agent);
  }

 private:
  ConnectorEnv() = default;
  void Configure(const ConnectorConfig& config);  // sizes every buffer
  void ClearGrid(bool planes = true);             // empties the interior
  void SetCell(int index, uint8_t value);  // keeps the float planes in sync
  void Generate();  // RandomWalkGenerator (docs/envs-connector.md, 'Behaviour')
  bool GenerateOnce();
  // keep_done: skip agents already done (valid within an episode).
  void RefreshMasksAndDone(bool keep_done = false);

  ConnectorConfig config_;
  EnvSpec spec_;
  int g_ = 0, n_ = 0, fov_ = 2, pad_ = 2, pw_ = 0, win_ = 5, time_limit_ = 0;
  int offsets_[kConnectorNumActions] = {0, 0, 0, 0, 0};
  Rng rng_;

  std::vector<uint8_t> grid_;  // padded, Jumanji values; kOutside off the grid
  std::vector<float>
      block_f_;  // padded blocker plane: head +1, trail -1, outside +1
  std::vector<float>
      target_f_;  // padded target plane: any target -1, outside +1
  std::vector<int> pos_, target_, start_;  // padded flat indices per agent
  std::vector<uint8_t> mask_;              // [N, 5]
  std::vector<uint8_t> done_;              // [N]
  std::vector<uint8_t> connected_before_, connected_after_;  // [N] step scratch
  std::vector<int> proposal_;  // [N] step scratch: target cell or -1
  // Padded; -1 = unclaimed (step/generator scratch).
  std::vector<int16_t> claim_;
  // Padded index / pw_ as (index * inv_pw_) >> 32: exact for index < 2^16
  // and pw_ < 2^16 (Configure checks). Per-cell row/col tables cost 4 bytes a
  // cell (4.6 KB at 30x30) that a batch of envs kept missing in cache.
  uint64_t inv_pw_ = 0;
  std::vector<int> walk_parent_;  // padded; previous cell of the generator walk
  std::vector<int> scratch_;      // generator scratch (cells, walkers)
  bool has_solution_ = false;
  int step_count_ = 0;
  bool terminal_ = false;
  bool truncated_ = false;
};

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_CONNECTOR_CONNECTOR_ENV_H_
