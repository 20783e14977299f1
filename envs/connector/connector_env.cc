// File: envs/connector/connector_env.cc
//
// Connector rules, generator, observation and scenario JSON
// (docs/envs-connector.md, 'Behaviour').
#include "envs/connector/connector_env.h"

#include <algorithm>
#include <cstring>
#include <iterator>
#include <sstream>
#include <utility>

#include "absl/strings/str_cat.h"
#include "common/logging.h"
#include "common/status_macros.h"
#include "envs/core/json_util.h"

namespace mtmarl::envs {
namespace {

absl::Status Invalid(const std::string& message) {
  return absl::InvalidArgumentError(message);
}

// Float planes of one cell value: blockers (head +1, trail -1) and the shared
// part of the target plane (every target -1); outside the grid both are +1.
inline void PlaneValues(uint8_t value, float* block, float* target) {
  if (value == ConnectorEnv::kOutside) {
    *block = 1.f;
    *target = 1.f;
    return;
  }
  *block = 0.f;
  *target = 0.f;
  if (value == kConnectorEmpty) return;
  switch ((value - 1) % 3) {
    case 0:
      *block = -1.f;  // PATH
      break;
    case 1:
      *block = 1.f;  // POSITION (head)
      break;
    default:
      *target = -1.f;  // TARGET
      break;
  }
}

// Copies a kWin x kWin window of a padded plane (row stride `stride`).
template <int kWin>
inline void CopyWindow(const float* src, int stride, float* dst) {
  for (int dr = 0; dr < kWin; ++dr) {
    std::memcpy(dst + dr * kWin, src + dr * stride, sizeof(float) * kWin);
  }
}

}  // namespace

// ---------------------------------------------------------------- config ---

absl::Status ConnectorConfig::Validate() const {
  if (grid_size < 3 || grid_size > 128) {
    return Invalid(absl::StrCat(
        "field 'config.grid_size': expected integer in [3, 128], got ",
        grid_size));
  }
  if (num_agents < 1 || num_agents > 84) {
    return Invalid(
        absl::StrCat("field 'config.num_agents': expected integer in [1, 84] "
                     "(cell values 3N+2 must fit a "
                     "byte), got ",
                     num_agents));
  }
  if (4 * num_agents > grid_size * grid_size) {
    return Invalid(absl::StrCat(
        "field 'config.num_agents': expected 4 * num_agents <= grid_size² = ",
        grid_size * grid_size,
        " (room for the generator to place every agent), got ", num_agents));
  }
  if (time_limit < 0) {
    return Invalid(
        absl::StrCat("field 'config.time_limit': expected integer >= 1, or 0 "
                     "for grid_size² (the paper's T = "
                     "G²), got ",
                     time_limit));
  }
  if (fov < 1 || fov > 8) {
    return Invalid(absl::StrCat(
        "field 'config.fov': expected integer in [1, 8], got ", fov));
  }
  return absl::OkStatus();
}

nlohmann::json ConnectorConfig::ToJson() const {
  return nlohmann::json{{"grid_size", grid_size},
                        {"num_agents", num_agents},
                        {"time_limit", time_limit},
                        {"fov", fov},
                        {"connected_reward", connected_reward},
                        {"timestep_reward", timestep_reward}};
}

absl::StatusOr<ConnectorConfig> ConnectorConfig::FromJson(
    const nlohmann::json& json) {
  namespace ju = json_util;
  const std::string where = "config";
  RETURN_IF_ERROR(ju::CheckKeys(json, where,
                                {"grid_size", "num_agents", "time_limit", "fov",
                                 "connected_reward", "timestep_reward"}));
  ConnectorConfig config;
  RETURN_IF_ERROR(
      ju::OptInt(json, where, "grid_size", 3, 128, &config.grid_size));
  RETURN_IF_ERROR(
      ju::OptInt(json, where, "num_agents", 1, 84, &config.num_agents));
  RETURN_IF_ERROR(ju::OptInt(json, where, "time_limit", -(1 << 30), 1 << 30,
                             &config.time_limit));
  RETURN_IF_ERROR(ju::OptInt(json, where, "fov", 1, 8, &config.fov));
  double connected = config.connected_reward, timestep = config.timestep_reward;
  RETURN_IF_ERROR(
      ju::OptDouble(json, where, "connected_reward", -1e6, 1e6, &connected));
  RETURN_IF_ERROR(
      ju::OptDouble(json, where, "timestep_reward", -1e6, 1e6, &timestep));
  config.connected_reward = static_cast<float>(connected);
  config.timestep_reward = static_cast<float>(timestep);
  RETURN_IF_ERROR(config.Validate());
  return config;
}

// ------------------------------------------------------------- lifecycle ---

absl::StatusOr<std::unique_ptr<ConnectorEnv>> ConnectorEnv::Create(
    const ConnectorConfig& config) {
  RETURN_IF_ERROR(config.Validate());
  std::unique_ptr<ConnectorEnv> env(new ConnectorEnv());
  env->Configure(config);
  env->Seed(0, 0);
  env->Reset();
  return env;
}

absl::StatusOr<std::unique_ptr<ConnectorEnv>> ConnectorEnv::CreateFromJson(
    const nlohmann::json& scenario) {
  std::unique_ptr<ConnectorEnv> env(new ConnectorEnv());
  env->Configure(ConnectorConfig{});
  RETURN_IF_ERROR(env->FromJson(scenario));
  return env;
}

void ConnectorEnv::Configure(const ConnectorConfig& config) {
  config_ = config;
  g_ = config.grid_size;
  n_ = config.num_agents;
  fov_ = config.fov;
  // At least 2: the generator reads the neighbours of a head's neighbours
  // without first checking that the neighbour is inside (branch-free).
  pad_ = std::max(fov_, 2);
  pw_ = g_ + 2 * pad_;
  win_ = 2 * fov_ + 1;
  time_limit_ = config.EffectiveTimeLimit();
  offsets_[kConnectorNoop] = 0;
  offsets_[kConnectorUp] = -pw_;
  offsets_[kConnectorRight] = 1;
  offsets_[kConnectorDown] = pw_;
  offsets_[kConnectorLeft] = -1;

  const size_t cells = static_cast<size_t>(pw_) * pw_;
  grid_.assign(cells, kOutside);
  block_f_.assign(cells, 1.f);
  target_f_.assign(cells, 1.f);
  claim_.assign(cells, -1);
  // ceil(2^32 / pw): floor(i * inv_pw_ / 2^32) == i / pw exactly for
  // i < 2^16 and pw < 2^16 (ObservationPositionsForEveryGridSizeAndFov
  // checks every size the config allows).
  MT_CHECK(cells < (size_t{1} << 16)) << "connector grid too large";
  inv_pw_ = ((uint64_t{1} << 32) + pw_ - 1) / pw_;
  walk_parent_.assign(cells, -1);
  scratch_.clear();
  scratch_.reserve(static_cast<size_t>(g_) * g_);
  ClearGrid();
  pos_.assign(n_, 0);
  target_.assign(n_, 0);
  start_.assign(n_, 0);
  mask_.assign(static_cast<size_t>(n_) * kConnectorNumActions, 0);
  done_.assign(n_, 0);
  connected_before_.assign(n_, 0);
  connected_after_.assign(n_, 0);
  proposal_.assign(n_, -1);
  has_solution_ = false;
  step_count_ = 0;
  terminal_ = false;
  truncated_ = false;

  spec_ = EnvSpec{};
  spec_.family = "connector";
  spec_.num_agents = n_;
  spec_.obs_dim = config.ObsDim();
  spec_.num_actions = kConnectorNumActions;
  spec_.time_limit = time_limit_;
  ObsBlock block;
  block.name = "features";
  block.count = 1;
  block.width = spec_.obs_dim;
  block.pad.assign(block.width, 0.f);
  spec_.blocks = {block};
}

void ConnectorEnv::ClearGrid(bool planes) {
  for (int r = 0; r < g_; ++r) {
    const int base = Index(r, 0);
    std::memset(&grid_[base], kConnectorEmpty, g_);
    if (!planes) continue;
    std::fill(&block_f_[base], &block_f_[base] + g_, 0.f);
    std::fill(&target_f_[base], &target_f_[base] + g_, 0.f);
  }
}

void ConnectorEnv::SetCell(int index, uint8_t value) {
  grid_[index] = value;
  PlaneValues(value, &block_f_[index], &target_f_[index]);
}

void ConnectorEnv::Seed(uint64_t seed, uint64_t instance) {
  rng_.Seed(seed, instance);
}

void ConnectorEnv::Reset() {
  Generate();
  step_count_ = 0;
  terminal_ = false;
  truncated_ = false;
  RefreshMasksAndDone();
}

// ------------------------------------------------------------- generator ---

void ConnectorEnv::Generate() {
  // With 4N <= G² a start with a free neighbour always exists (the empty cells
  // outnumber any independent set of the grid), so one pass always succeeds;
  // the loop is a guard only.
  for (int attempt = 0; attempt < 64; ++attempt) {
    if (GenerateOnce()) return;
  }
  MT_CHECK(false) << "connector generator failed to place agents (config "
                     "validated 4N <= G²)";
}

bool ConnectorEnv::GenerateOnce() {
  ClearGrid(/*planes=*/false);
  // Local copies of the members: the byte stores into the grid could
  // otherwise alias them and force reloads inside every lambda call.
  uint8_t* const grid = grid_.data();
  int offsets[kConnectorNumActions];
  std::copy(std::begin(offsets_), std::end(offsets_), offsets);
  int* const pos = pos_.data();
  int* const walk_parent = walk_parent_.data();
  int* const proposal = proposal_.data();
  int16_t* const claim = claim_.data();
  const int n_agents = n_, g = g_;
  // A neighbour `n` of agent k's head is available if it is empty and touches
  // at most one cell of k's own wire (4-neighbourhood). `collect` finds the
  // available neighbours of `head` in action order (UP, RIGHT, DOWN, LEFT)
  // without a data-dependent branch (a cell's emptiness is a coin flip late
  // in the walk): bit a-1 of `avail` per action, then the options are its
  // set bits in order, as the scan with a push per hit listed them.
  int options[4];
  auto collect = [&](int k, int head) {
    const uint8_t path = ConnectorPathValue(k),
                  own_head = ConnectorHeadValue(k);
    unsigned avail = 0;
    for (int a = 1; a < kConnectorNumActions; ++a) {
      const int n = head + offsets[a];
      int own = 0;
      for (int b = 1; b < kConnectorNumActions; ++b) {
        const uint8_t v = grid[n + offsets[b]];
        own += (v == path) | (v == own_head);
      }
      avail |= static_cast<unsigned>((grid[n] == kConnectorEmpty) & (own <= 1))
               << (a - 1);
    }
    int count = 0;
    for (int a = 1; a < kConnectorNumActions; ++a) {
      options[count] = head + offsets[a];
      count += (avail >> (a - 1)) & 1;
    }
    return count;
  };

  // 1. Starts and first steps, agent by agent.
  for (int k = 0; k < n_agents; ++k) {
    int start = -1, count = 0;
    // Uniform over empty cells with an available neighbour: rejection
    // sampling, then an exhaustive scan if the grid is crowded.
    for (int tries = 0; tries < 64 && start < 0; ++tries) {
      const int cell =
          static_cast<int>(rng_.Below(static_cast<uint64_t>(g) * g));
      const int index = Index(cell / g, cell % g);
      if (grid[index] != kConnectorEmpty) continue;
      count = collect(k, index);
      if (count > 0) start = index;
    }
    if (start < 0) {
      scratch_.clear();
      for (int r = 0; r < g_; ++r) {
        for (int c = 0; c < g_; ++c) {
          const int index = Index(r, c);
          if (grid[index] == kConnectorEmpty && collect(k, index) > 0)
            scratch_.push_back(index);
        }
      }
      if (scratch_.empty()) return false;
      start = scratch_[rng_.Below(scratch_.size())];
      count = collect(k, start);
    }
    const int first = options[count == 1 ? 0 : rng_.Below(count)];
    start_[k] = start;
    // The walk writes grid_ only; the float planes are rebuilt at the end.
    grid[start] = static_cast<uint8_t>(ConnectorPathValue(k));
    grid[first] = static_cast<uint8_t>(ConnectorHeadValue(k));
    walk_parent[start] = -1;
    walk_parent[first] = start;
    pos[k] = first;
  }

  // 2. Simultaneous random walk until no agent can move (higher id wins).
  // Cells only ever fill up, so an agent without an available neighbour never
  // gets one again: `scratch_` keeps the agents still walking, in id order.
  scratch_.clear();
  for (int k = 0; k < n_agents; ++k) scratch_.push_back(k);
  int* const walkers = scratch_.data();
  size_t live = scratch_.size();
  while (live > 0) {
    size_t kept = 0;
    for (size_t i = 0; i < live; ++i) {
      const int k = walkers[i];
      const int count = collect(k, pos[k]);
      if (count == 0) continue;
      const int choice = options[count == 1 ? 0 : rng_.Below(count)];
      proposal[k] = choice;
      claim[choice] = static_cast<int16_t>(k);
      walkers[kept++] = k;
    }
    live = kept;
    for (size_t i = 0; i < live; ++i) {
      const int k = walkers[i];
      const int c = proposal[k];
      if (claim[c] != k) continue;
      grid[pos[k]] = static_cast<uint8_t>(ConnectorPathValue(k));
      grid[c] = static_cast<uint8_t>(ConnectorHeadValue(k));
      walk_parent[c] = pos[k];
      pos[k] = c;
    }
    for (size_t i = 0; i < live; ++i) claim[proposal[walkers[i]]] = -1;
  }
  scratch_.clear();

  // 3. Targets are the walk ends; the episode grid keeps only heads/targets.
  ClearGrid();
  for (int k = 0; k < n_; ++k) {
    target_[k] = pos_[k];
    pos_[k] = start_[k];
    SetCell(start_[k], ConnectorHeadValue(k));
    SetCell(target_[k], ConnectorTargetValue(k));
  }
  has_solution_ = true;
  return true;
}

std::vector<ConnectorEnv::Cell> ConnectorEnv::GeneratorSolution(
    int agent) const {
  std::vector<Cell> path;
  if (!has_solution_) return path;
  for (int c = target_[agent]; c >= 0; c = walk_parent_[c]) {
    path.push_back(ToCell(c));
    if (c == start_[agent]) break;
  }
  std::reverse(path.begin(), path.end());
  return path;
}

// ------------------------------------------------------------------ step ---

void ConnectorEnv::RefreshMasksAndDone(bool keep_done) {
  // Local copies: byte stores would otherwise force reloads of every member.
  const uint8_t* grid = grid_.data();
  const int* pos = pos_.data();
  const int* target = target_.data();
  uint8_t* mask = mask_.data();
  uint8_t* done = done_.data();
  const int up = offsets_[kConnectorUp], right = offsets_[kConnectorRight],
            down = offsets_[kConnectorDown], left = offsets_[kConnectorLeft];
  const int n = n_;
  for (int k = 0; k < n; ++k) {
    // Done is permanent (cells never empty again), and a done agent's mask is
    // [1, 0, 0, 0, 0]: nothing to recompute.
    if (keep_done && done[k]) continue;
    uint8_t* m = mask + k * kConnectorNumActions;
    const int head = pos[k];
    const bool free = head != target[k];  // not connected
    const uint8_t own = static_cast<uint8_t>(ConnectorTargetValue(k));
    const uint8_t vu = grid[head + up], vr = grid[head + right],
                  vd = grid[head + down], vl = grid[head + left];
    const uint8_t mu = free & ((vu == kConnectorEmpty) | (vu == own));
    const uint8_t mr = free & ((vr == kConnectorEmpty) | (vr == own));
    const uint8_t md = free & ((vd == kConnectorEmpty) | (vd == own));
    const uint8_t ml = free & ((vl == kConnectorEmpty) | (vl == own));
    m[0] = 1;
    m[1] = mu;
    m[2] = mr;
    m[3] = md;
    m[4] = ml;
    done[k] = !(mu | mr | md | ml);
  }
}

void ConnectorEnv::Step(absl::Span<const int32_t> actions,
                        absl::Span<float> rewards, StepResult* result) {
  if (terminal_) {
    std::fill(rewards.begin(), rewards.end(), 0.f);
    result->team_reward = 0.f;
    result->terminated = !truncated_;
    result->truncated = truncated_;
    return;
  }
  // 1. Independent moves on the start-of-step grid; claims resolve conflicts
  // (ascending ids overwrite, so the highest id wins, as the max-merge does).
  const int n = n_;
  uint8_t* grid = grid_.data();
  float* block = block_f_.data();
  float* target_plane = target_f_.data();
  int* pos = pos_.data();
  const int* target = target_.data();
  int* proposal = proposal_.data();
  int16_t* claim = claim_.data();
  uint8_t* before = connected_before_.data();
  uint8_t* after = connected_after_.data();
  bool any_move = false;
  for (int k = 0; k < n; ++k) {
    const bool is_connected = pos[k] == target[k];
    before[k] = is_connected;
    proposal[k] = -1;
    const int32_t a = actions[k];
    if (a <= kConnectorNoop || a >= kConnectorNumActions || is_connected)
      continue;
    const int c = pos[k] + offsets_[a];
    const uint8_t v = grid[c];
    if (v != kConnectorEmpty && v != ConnectorTargetValue(k)) continue;
    proposal[k] = c;
    claim[c] = static_cast<int16_t>(k);
    any_move = true;
  }
  // 2. Merge: winners move (old cell -> PATH, new cell -> HEAD); losers stay.
  if (any_move) {
    for (int k = 0; k < n; ++k) {
      const int c = proposal[k];
      if (c < 0) continue;
      if (claim[c] == k) {
        const int old = pos[k];
        grid[old] = static_cast<uint8_t>(ConnectorPathValue(k));
        block[old] = -1.f;  // trail
        grid[c] = static_cast<uint8_t>(ConnectorHeadValue(k));
        block[c] = 1.f;         // head
        target_plane[c] = 0.f;  // an entered own target vanishes
        pos[k] = c;
      }
    }
    for (int k = 0; k < n; ++k) {
      if (proposal[k] >= 0) claim[proposal[k]] = -1;
    }
  }
  for (int k = 0; k < n; ++k) after[k] = pos[k] == target[k];
  // 3. DenseRewardFn; the team reward is the mean (docs/envs-connector.md,
  // 'Behaviour').
  ConnectorDenseReward(config_, connected_before_, connected_after_, rewards);
  float sum = 0.f;
  for (int k = 0; k < n_; ++k) sum += rewards[k];
  result->team_reward = sum / static_cast<float>(n_);
  // 4.-6. Masks, done flags, step count, episode end.
  RefreshMasksAndDone(/*keep_done=*/true);
  ++step_count_;
  bool all_done = true;
  for (int k = 0; k < n_; ++k) all_done &= done_[k] != 0;
  const bool time_up = step_count_ >= time_limit_;
  terminal_ = all_done || time_up;
  truncated_ = time_up && !all_done;
  result->terminated = all_done;
  result->truncated = truncated_;
}

void ConnectorEnv::WriteDiscounts(absl::Span<float> out) const {
  for (int k = 0; k < n_; ++k)
    out[k] = terminal_ ? 0.f : (done_[k] ? 0.f : 1.f);
}

// ----------------------------------------------------------- observation ---

void ConnectorEnv::WriteObservations(absl::Span<float> out) const {
  const int offset = 0;
  WritePaddedObservations(out.data(), spec_.obs_dim, &offset);
}

void ConnectorEnv::WritePaddedObservations(float* out, size_t row_stride,
                                           const int* block_offsets) const {
  const int plane = win_ * win_;
  const float inv_area = 1.f / static_cast<float>(g_ * g_);  // quirk: G², not G
  const float* block = block_f_.data();
  const float* target_plane = target_f_.data();
  const int* pos = pos_.data();
  const int* target = target_.data();
  const int n = n_, pw = pw_, pad = pad_, fov = fov_, win = win_;
  const uint64_t inv_pw = inv_pw_;
  // Grid (row, col) of a padded index.
  auto row_col = [inv_pw, pw, pad](int index, int* r, int* c) {
    const int pr =
        static_cast<int>((static_cast<uint64_t>(index) * inv_pw) >> 32);
    *r = pr - pad;
    *c = index - pr * pw - pad;
  };
  for (int k = 0; k < n; ++k) {
    float* row = out + k * row_stride + block_offsets[0];
    const int head = pos[k];
    int hr, hc;
    row_col(head, &hr, &hc);
    row[0] = static_cast<float>(hr) * inv_area;
    row[1] = static_cast<float>(hc) * inv_area;
    const bool is_connected = head == target[k];
    int tr = 0, tc = 0;
    if (!is_connected) row_col(target[k], &tr, &tc);
    row[2] = static_cast<float>(tr) * inv_area;
    row[3] = static_cast<float>(tc) * inv_area;
    float* blockers = row + 4;
    float* targets = blockers + plane;
    const int origin = head - fov * pw - fov;
    if (win == 5) {  // fov 2, every paper task: fixed-size copies
      CopyWindow<5>(block + origin, pw, blockers);
      CopyWindow<5>(target_plane + origin, pw, targets);
    } else {
      for (int dr = 0; dr < win; ++dr) {
        const int src = origin + dr * pw;
        std::memcpy(blockers + dr * win, block + src, sizeof(float) * win);
        std::memcpy(targets + dr * win, target_plane + src,
                    sizeof(float) * win);
      }
    }
    if (!is_connected) {
      const int dr = tr - hr, dc = tc - hc;
      if (dr >= -fov && dr <= fov && dc >= -fov && dc <= fov) {
        targets[(dr + fov) * win + (dc + fov)] = 1.f;
      }
    }
  }
}

void ConnectorEnv::WriteActionMasks(absl::Span<uint8_t> out) const {
  std::memcpy(out.data(), mask_.data(), mask_.size());
}

// ---------------------------------------------------------------- extras ---

int ConnectorEnv::num_connections() const {
  int count = 0;
  for (int k = 0; k < n_; ++k) count += connected(k);
  return count;
}

int ConnectorEnv::total_path_length() const {
  int paths = 0;
  for (int r = 0; r < g_; ++r) {
    for (int c = 0; c < g_; ++c) {
      const uint8_t v = grid_[Index(r, c)];
      paths += v != kConnectorEmpty && (v - 1) % 3 == 0;
    }
  }
  return paths + n_;
}

EpisodeInfo ConnectorEnv::episode_info() const {
  EpisodeInfo info;
  info.connections = num_connections();
  return info;
}

std::unique_ptr<Env> ConnectorEnv::Clone() const {
  return std::unique_ptr<Env>(new ConnectorEnv(*this));
}

// ---------------------------------------------------------- scenario JSON ---

nlohmann::json ConnectorEnv::ToJson() const {
  nlohmann::json grid = nlohmann::json::array();
  for (int r = 0; r < g_; ++r) {
    nlohmann::json row = nlohmann::json::array();
    for (int c = 0; c < g_; ++c)
      row.push_back(static_cast<int>(grid_[Index(r, c)]));
    grid.push_back(std::move(row));
  }
  nlohmann::json agents = nlohmann::json::array();
  for (int k = 0; k < n_; ++k) {
    const Cell s = start(k), p = position(k), t = target(k);
    agents.push_back({{"start", {s.row, s.col}},
                      {"position", {p.row, p.col}},
                      {"target", {t.row, t.col}}});
  }
  nlohmann::json state = {{"step_count", step_count_},
                          {"grid", std::move(grid)},
                          {"agents", std::move(agents)}};
  return nlohmann::json{{"family", "connector"},
                        {"config", config_.ToJson()},
                        {"state", std::move(state)},
                        {"rng", rng_.SerializeState()}};
}

namespace {

absl::StatusOr<ConnectorEnv::Cell> ParseCell(const nlohmann::json& agent,
                                             const std::string& where,
                                             const char* key, int g) {
  const nlohmann::json* pair = nullptr;
  RETURN_IF_ERROR(json_util::GetArray(agent, where, key, 2, &pair));
  const std::string path = json_util::FieldPath(where, key);
  ConnectorEnv::Cell cell;
  RETURN_IF_ERROR(json_util::AsInt((*pair)[0], json_util::IndexPath(path, 0), 0,
                                   g - 1, &cell.row));
  RETURN_IF_ERROR(json_util::AsInt((*pair)[1], json_util::IndexPath(path, 1), 0,
                                   g - 1, &cell.col));
  return cell;
}

}  // namespace

absl::Status ConnectorEnv::FromJson(const nlohmann::json& scenario) {
  namespace ju = json_util;
  const nlohmann::json* config_json = nullptr;
  const nlohmann::json* state = nullptr;
  RETURN_IF_ERROR(
      ju::ReadEnvelope(scenario, "connector", &config_json, &state));
  ASSIGN_OR_RETURN(const ConnectorConfig config,
                   ConnectorConfig::FromJson(*config_json));
  ConnectorEnv tmp;
  tmp.Configure(config);
  const int g = config.grid_size, n = config.num_agents;

  RETURN_IF_ERROR(
      ju::CheckKeys(*state, "state", {"step_count", "grid", "agents"}));
  RETURN_IF_ERROR(ju::OptInt(*state, "state", "step_count", 0, tmp.time_limit_,
                             &tmp.step_count_));

  const nlohmann::json* grid = nullptr;
  RETURN_IF_ERROR(ju::GetArray(*state, "state", "grid", g, &grid));
  std::vector<int> head_count(n, 0), target_count(n, 0);
  const std::string legend = absl::StrCat(
      " (0 empty, 1+3k trail, 2+3k head, 3+3k target of agent k < ", n, ")");
  for (int r = 0; r < g; ++r) {
    const nlohmann::json& row = (*grid)[r];
    const std::string row_path = ju::IndexPath("state.grid", r);
    if (!row.is_array() || static_cast<int>(row.size()) != g) {
      return Invalid(absl::StrCat("field '", row_path, "': expected array of ",
                                  g, " integers (config.grid_size), got ",
                                  ju::Describe(row)));
    }
    for (int c = 0; c < g; ++c) {
      int value = 0;
      const absl::Status st =
          ju::AsInt(row[c], ju::IndexPath(row_path, c), 0, 3 * n, &value);
      if (!st.ok()) return Invalid(absl::StrCat(st.message(), legend));
      tmp.SetCell(tmp.Index(r, c), static_cast<uint8_t>(value));
      if (value != kConnectorEmpty) {
        const int k = (value - 1) / 3, type = (value - 1) % 3;
        if (type == 1) ++head_count[k];
        if (type == 2) ++target_count[k];
      }
    }
  }

  const nlohmann::json* agents = nullptr;
  RETURN_IF_ERROR(ju::GetArray(*state, "state", "agents", n, &agents));
  for (int k = 0; k < n; ++k) {
    const nlohmann::json& a = (*agents)[k];
    const std::string where = ju::IndexPath("state.agents", k);
    RETURN_IF_ERROR(ju::CheckKeys(a, where, {"position", "target", "start"}));
    ASSIGN_OR_RETURN(const Cell pos, ParseCell(a, where, "position", g));
    ASSIGN_OR_RETURN(const Cell target, ParseCell(a, where, "target", g));
    Cell start = pos;
    if (a.contains("start") && !a["start"].is_null()) {
      ASSIGN_OR_RETURN(start, ParseCell(a, where, "start", g));
    }
    const int head_value = ConnectorHeadValue(k),
              target_value = ConnectorTargetValue(k);
    const int at_pos = tmp.grid_[tmp.Index(pos.row, pos.col)];
    if (at_pos != head_value || head_count[k] != 1) {
      return Invalid(absl::StrCat(
          "field '", where,
          ".position': expected the only cell of state.grid holding head "
          "value ",
          head_value, " (2 + 3k); the grid has ", head_count[k],
          " such cells and state.grid[", pos.row, "][", pos.col,
          "] = ", at_pos));
    }
    if (pos == target) {
      if (target_count[k] != 0) {
        return Invalid(absl::StrCat(
            "field '", where,
            ".target': a connected agent (position == target) expects "
            "no cell with target value ",
            target_value, " in state.grid; found ", target_count[k]));
      }
    } else {
      const int at_target = tmp.grid_[tmp.Index(target.row, target.col)];
      if (at_target != target_value || target_count[k] != 1) {
        return Invalid(absl::StrCat(
            "field '", where,
            ".target': expected the only cell of state.grid holding "
            "target value ",
            target_value, " (3 + 3k); the grid has ", target_count[k],
            " such cells and state.grid[", target.row, "][", target.col,
            "] = ", at_target));
      }
    }
    tmp.pos_[k] = tmp.Index(pos.row, pos.col);
    tmp.target_[k] = tmp.Index(target.row, target.col);
    tmp.start_[k] = tmp.Index(start.row, start.col);
  }

  tmp.rng_ = rng_;
  std::string rng_state;
  RETURN_IF_ERROR(ju::OptString(scenario, "", "rng", &rng_state));
  if (!rng_state.empty()) {
    const absl::Status restored = tmp.rng_.RestoreState(rng_state);
    if (!restored.ok()) {
      return Invalid(
          absl::StrCat("field 'rng': expected the string ToJson writes "
                       "(xoshiro256ss:<64 hex digits>): ",
                       restored.message()));
    }
  }

  tmp.has_solution_ = false;
  tmp.RefreshMasksAndDone();
  bool all_done = true;
  for (int k = 0; k < n; ++k) all_done &= tmp.done_[k] != 0;
  const bool time_up = tmp.step_count_ >= tmp.time_limit_;
  tmp.terminal_ = all_done || time_up;
  tmp.truncated_ = time_up && !all_done;
  *this = std::move(tmp);
  return absl::OkStatus();
}

// ---------------------------------------------------------------- render ---

std::string ConnectorEnv::Render() const {
  int digits = 1;
  for (int m = n_ - 1; m >= 10; m /= 10) ++digits;
  const int width = 1 + digits;
  std::ostringstream out;
  out << "connector " << g_ << "x" << g_ << ", " << n_ << " agents, step "
      << step_count_ << "/" << time_limit_ << ", connected "
      << num_connections() << "/" << n_
      << (terminal_ ? (truncated_ ? ", truncated" : ", terminated") : "")
      << "\n";
  std::string line;
  for (int r = 0; r < g_; ++r) {
    line.clear();
    for (int c = 0; c < g_; ++c) {
      const uint8_t v = grid_[Index(r, c)];
      std::string token;
      if (v == kConnectorEmpty) {
        token = ".";
      } else {
        static const char kType[3] = {'=', 'H', 'T'};
        token = absl::StrCat(std::string(1, kType[(v - 1) % 3]), (v - 1) / 3);
      }
      token.resize(width, ' ');
      line += token;
      line += ' ';
    }
    while (!line.empty() && line.back() == ' ') line.pop_back();
    out << line << "\n";
  }
  out << "legend: Hk head, Tk target, =k trail of agent k, . empty\n";
  return out.str();
}

}  // namespace mtmarl::envs
