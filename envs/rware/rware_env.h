// File: envs/rware/rware_env.h
//
// RwareEnv: the C++ version of Jumanji's `RobotWarehouse-v0`
// (docs/envs-rware.md, 'Rules'), quirks included: agents are processed
// sequentially in index order against the grid as already changed by lower
// indices; any agent collision (two agents in one cell, a swap, or a
// lower-index agent following a higher one) terminates the episode; a NOOP (or
// a masked action turned into NOOP) drops a carried shelf on a shelf slot; the
// time limit is reported upstream as a termination (discount 0) while
// StepResult reports it as `truncated` (docs/envs.md, 'Episode ends'). One
// shared reward, +1 per delivery, repeated to every agent.
//
// Owns: the episode state (agents, shelves, request queue, the two grid
// channels padded by the sensor range so the observation window needs no
// bounds checks, the cached action mask), its layout tables and its RNG.
// Every buffer is sized at construction: Reset, Step, WriteObservations and
// WriteActionMasks allocate nothing.
//
// Thread-safety: not thread-safe; distinct instances are independent.
#ifndef MTMARL_ENVS_RWARE_RWARE_ENV_H_
#define MTMARL_ENVS_RWARE_RWARE_ENV_H_

#include <array>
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

// Every parameter of one RWARE task. Defaults are the paper's tiny-2ag
// (docs/envs-rware.md, 'Rules'): h = 8, sensor range 1, Q = N, T = 500.
struct RwareConfig {
  int shelf_rows = 1;     // R: rows of shelf blocks, 1..16
  int shelf_columns = 3;  // C: columns of shelf blocks, odd, 1..31
  int column_height =
      8;  // h: slots per shelf column, 1..32 (8 for every paper task)
  int num_agents = 2;  // N: 1..255 and N <= H*W
  int sensor_range =
      1;  // window radius: (2r+1)² cells, 0..5 (1 for every paper task)
  int request_queue_size = 2;  // Q: requested shelves, 1 <= Q < #shelves (Q =
                               // N, docs/envs-rware.md, 'Rules')
  int time_limit =
      500;  // T: steps per episode, >= 1 (docs/envs-rware.md, 'Rules')

  int rows() const { return (column_height + 1) * shelf_rows + 2; }  // H
  int cols() const { return 3 * shelf_columns + 1; }                 // W
  // Number of shelf slots (= number of shelves) of the layout
  // (docs/envs-rware.md, 'Rules').
  int NumShelves() const;
  // 8 + 5 (S² - 1) + 2 S² with S = 2 r + 1 (66 for r = 1).
  int ObsDim() const {
    const int s2 = (2 * sensor_range + 1) * (2 * sensor_range + 1);
    return 8 + 5 * (s2 - 1) + 2 * s2;
  }

  // INVALID_ARGUMENT naming the offending field and its allowed range.
  absl::Status Validate() const;
  nlohmann::json ToJson() const;
  // Missing fields keep their defaults; unknown fields and wrong types are
  // INVALID_ARGUMENT. The result is validated.
  static absl::StatusOr<RwareConfig> FromJson(const nlohmann::json& json);
  bool operator==(const RwareConfig& o) const;
};

// Actions (docs/envs-rware.md, 'Rules').
enum RwareAction : int32_t {
  kRwareNoop = 0,
  kRwareForward = 1,
  kRwareLeft = 2,
  kRwareRight = 3,
  kRwareToggleLoad = 4,
};
inline constexpr int kRwareNumActions = 5;

// Directions (docs/envs-rware.md, 'Rules'): UP = row-1, RIGHT = col+1, DOWN =
// row+1, LEFT = col-1.
enum RwareDir : int8_t {
  kRwareUp = 0,
  kRwareRightDir = 1,
  kRwareDown = 2,
  kRwareLeftDir = 3
};
inline constexpr int kRwareDx[4] = {-1, 0, 1, 0};
inline constexpr int kRwareDy[4] = {0, 1, 0, -1};

struct RwareAgent {
  int16_t x = 0;  // row
  int16_t y = 0;  // col
  int8_t dir = kRwareUp;
  int8_t carrying = 0;
};

struct RwareShelf {
  int16_t x = 0;
  int16_t y = 0;
  int8_t requested = 0;
};

class RwareEnv final : public Env, public PaddedObservationWriter {
 public:
  // Validates `config`; the env is seeded with (seed, instance) and Reset().
  static absl::StatusOr<std::unique_ptr<RwareEnv>> Create(
      const RwareConfig& config, uint64_t seed = 0, uint64_t instance = 0);
  // Builds an env from a scenario (its config and state), see
  // docs/scenario-json-rware.md.
  static absl::StatusOr<std::unique_ptr<RwareEnv>> CreateFromJson(
      const nlohmann::json& scenario);

  RwareEnv(const RwareEnv&) = default;
  RwareEnv& operator=(const RwareEnv&) = default;

  // Env interface.
  const EnvSpec& spec() const override { return spec_; }
  void Seed(uint64_t seed, uint64_t instance) override;
  void Reset() override;
  void Step(absl::Span<const int32_t> actions, absl::Span<float> rewards,
            StepResult* result) override;
  void WriteObservations(absl::Span<float> out) const override;
  void WriteActionMasks(absl::Span<uint8_t> out) const override;
  // PaddedObservationWriter: the same rows, the one block at
  // block_offsets[0].
  void WritePaddedObservations(float* out, size_t row_stride,
                               const int* block_offsets) const override;
  int step_count() const override { return step_count_; }
  EpisodeInfo episode_info() const override;
  // {"family": "rware", "config": {...}, "state": {...}, "rng": "..."}.
  nlohmann::json ToJson() const override;
  // The config, when present, must equal this env's config (the env cannot
  // change size); "rng", when present, restores the RNG. Agents must occupy
  // distinct cells unless "terminated" is true (a collision state).
  absl::Status FromJson(const nlohmann::json& scenario) override;
  std::string Render() const override;
  std::unique_ptr<Env> Clone() const override;

  // Read-only state, for the expert and tests. Coordinates are (row, col).
  const RwareConfig& config() const { return config_; }
  int rows() const { return rows_; }
  int cols() const { return cols_; }
  int num_agents() const { return config_.num_agents; }
  int num_shelves() const { return static_cast<int>(shelves_.size()); }
  const RwareAgent& agent(int i) const { return agents_[i]; }
  const RwareShelf& shelf(int k) const { return shelves_[k]; }
  absl::Span<const int32_t> request_queue() const { return queue_; }
  bool InQueue(int shelf) const { return in_queue_[shelf] != 0; }
  bool IsHighway(int x, int y) const { return highway_[Pad(x, y)] != 0; }
  bool IsGoal(int x, int y) const;
  // Goal cells (row H-1, cols W/2-1 and W/2), in delivery order.
  const std::array<std::array<int, 2>, 2>& goals() const { return goals_; }
  // Home slot of shelf k = k-th non-highway cell in row-major order.
  std::array<int, 2> slot(int k) const { return {slot_x_[k], slot_y_[k]}; }
  // AGENT / SHELF channel at a cell: agent index / shelf id (0-based), or -1.
  int AgentAt(int x, int y) const {
    return static_cast<int>(agent_grid_[Pad(x, y)]) - 1;
  }
  int ShelfAt(int x, int y) const {
    return static_cast<int>(shelf_grid_[Pad(x, y)]) - 1;
  }
  // The cached action mask used to filter the next step's actions
  // (docs/envs-rware.md, 'Rules').
  bool Legal(int agent, int action) const {
    return mask_[agent * kRwareNumActions + action] != 0;
  }
  bool terminated() const { return terminated_; }
  bool truncated() const { return truncated_; }
  // Upstream (Jumanji) discount of the last step: 0 after any episode end,
  // the time limit included (docs/envs-rware.md, 'Rules', RW-4), else 1.
  float upstream_discount() const {
    return (terminated_ || truncated_) ? 0.f : 1.f;
  }
  int deliveries() const { return deliveries_; }

 private:
  RwareEnv() = default;
  void Configure(const RwareConfig& config);
  int Pad(int x, int y) const { return (x + pad_) * stride_ + (y + pad_); }
  void RebuildGridsAndMask();
  void RebuildShelfClasses();
  void ComputeMask();
  absl::Status LoadState(const nlohmann::json& state,
                         const nlohmann::json* rng);

  RwareConfig config_;
  EnvSpec spec_;
  int rows_ = 0, cols_ = 0;
  int pad_ = 0, stride_ = 0;  // padded grid: (rows + 2 pad) x (cols + 2 pad)
  int win_ = 1;               // S = 2 r + 1
  std::array<std::array<int, 2>, 2> goals_{};
  std::array<int, 2> goal_cell_{};        // padded indices of the goals
  std::vector<uint8_t> highway_;          // padded; 1 = highway
  std::vector<int16_t> slot_x_, slot_y_;  // home slot per shelf
  std::vector<int32_t> window_offsets_;   // S² padded offsets, row-major
  // SHELF channel and shelf classes with every shelf on its home slot and
  // none requested (Reset copies them).
  std::vector<uint16_t> home_shelf_grid_;
  std::vector<uint8_t> home_shelf_cls_;

  // Episode state.
  std::vector<RwareAgent> agents_;
  std::vector<RwareShelf> shelves_;
  std::vector<int32_t> queue_;        // Q shelf ids
  std::vector<uint8_t> in_queue_;     // per shelf: 1 if in queue_
  std::vector<uint16_t> agent_grid_;  // padded AGENT channel: index + 1
  std::vector<uint16_t> shelf_grid_;  // padded SHELF channel: id + 1
  // Padded mirror of the SHELF channel for the observation: 0 no shelf,
  // 1 shelf, 2 requested shelf (branch-free window reads).
  std::vector<uint8_t> shelf_cls_;
  std::vector<uint8_t> mask_;  // [N, 5], cached from the previous step
  // Observation scratch: [N + 1] agent class (0, or 1 + dir) by AGENT
  // channel value, filled by each observation write.
  mutable std::vector<uint8_t> cls_by_id_;
  std::vector<int32_t> scratch_;  // generator permutation, size max(H*W, S)
  int step_count_ = 0;
  int deliveries_ = 0;
  bool terminated_ = false;
  bool truncated_ = false;
  Rng rng_;
};

}  // namespace mtmarl::envs

#endif  // MTMARL_ENVS_RWARE_RWARE_ENV_H_
