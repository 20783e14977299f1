// File: envs/rware/rware_env.cc
#include "envs/rware/rware_env.h"

#include <algorithm>
#include <cstring>
#include <utility>

#include "absl/strings/str_cat.h"
#include "common/logging.h"
#include "common/status_macros.h"
#include "envs/core/json_util.h"

namespace mtmarl::envs {
namespace {

using json = nlohmann::json;

namespace ju = json_util;

// json_util's messages with the offending value written in full (positions
// and ids read better as [5,3] than as "array of 2 elements").
absl::Status Bad(const std::string& field, const std::string& expected,
                 const json* got) {
  return got == nullptr ? ju::MissingField(field, expected)
                        : ju::FieldErrorText(field, expected, got->dump());
}

// Reads "pos": [row, col] inside the grid.
absl::Status ReadPos(const json& obj, const std::string& where, int rows,
                     int cols, int* x, int* y) {
  const std::string field = ju::FieldPath(where, "pos");
  const std::string expected =
      absl::StrCat("[row, col] with row in [0, ", rows - 1, "] and col in [0, ",
                   cols - 1, "]");
  auto it = obj.find("pos");
  if (it == obj.end() || it->is_null()) return Bad(field, expected, nullptr);
  const json& p = *it;
  if (!p.is_array() || p.size() != 2 || !p[0].is_number_integer() ||
      !p[1].is_number_integer()) {
    return Bad(field, expected, &p);
  }
  const int64_t r = p[0].get<int64_t>(), c = p[1].get<int64_t>();
  if (r < 0 || r >= rows || c < 0 || c >= cols) return Bad(field, expected, &p);
  *x = static_cast<int>(r);
  *y = static_cast<int>(c);
  return absl::OkStatus();
}

bool HighwayCell(const RwareConfig& c, int x, int y) {
  const int h = c.column_height, H = c.rows(), W = c.cols();
  return y % 3 == 0 || x % (h + 1) == 0 || x == H - 1 ||
         (x > H - (h + 3) && (y == W / 2 - 1 || y == W / 2));
}

}  // namespace

// ---------------------------------------------------------------- config --

int RwareConfig::NumShelves() const {
  int n = 0;
  for (int x = 0; x < rows(); ++x) {
    for (int y = 0; y < cols(); ++y) n += HighwayCell(*this, x, y) ? 0 : 1;
  }
  return n;
}

absl::Status RwareConfig::Validate() const {
  auto range = [](const char* name, int v, int lo, int hi) -> absl::Status {
    if (v < lo || v > hi) {
      return absl::InvalidArgumentError(
          absl::StrCat("field 'config.", name, "': expected integer in [", lo,
                       ", ", hi, "], got ", v));
    }
    return absl::OkStatus();
  };
  RETURN_IF_ERROR(range("shelf_rows", shelf_rows, 1, 16));
  RETURN_IF_ERROR(range("shelf_columns", shelf_columns, 1, 31));
  if (shelf_columns % 2 == 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("field 'config.shelf_columns': expected an odd integer "
                     "(the goals sit below the "
                     "middle aisle), got ",
                     shelf_columns));
  }
  RETURN_IF_ERROR(range("column_height", column_height, 1, 32));
  RETURN_IF_ERROR(range("sensor_range", sensor_range, 0, 5));
  RETURN_IF_ERROR(
      range("num_agents", num_agents, 1, std::min(255, rows() * cols())));
  const int shelves = NumShelves();
  if (shelves < 2) {
    return absl::InvalidArgumentError(
        "config: the layout has fewer than 2 shelves");
  }
  RETURN_IF_ERROR(
      range("request_queue_size", request_queue_size, 1, shelves - 1));
  RETURN_IF_ERROR(range("time_limit", time_limit, 1, 1000000));
  return absl::OkStatus();
}

nlohmann::json RwareConfig::ToJson() const {
  return json{{"shelf_rows", shelf_rows},
              {"shelf_columns", shelf_columns},
              {"column_height", column_height},
              {"num_agents", num_agents},
              {"sensor_range", sensor_range},
              {"request_queue_size", request_queue_size},
              {"time_limit", time_limit}};
}

absl::StatusOr<RwareConfig> RwareConfig::FromJson(const nlohmann::json& j) {
  RwareConfig c;
  const std::string w = "config";
  RETURN_IF_ERROR(ju::CheckKeys(
      j, w,
      {"shelf_rows", "shelf_columns", "column_height", "num_agents",
       "sensor_range", "request_queue_size", "time_limit"}));
  constexpr int64_t kBig = 1000000;
  RETURN_IF_ERROR(ju::OptInt(j, w, "shelf_rows", 1, 16, &c.shelf_rows));
  RETURN_IF_ERROR(ju::OptInt(j, w, "shelf_columns", 1, 31, &c.shelf_columns));
  RETURN_IF_ERROR(ju::OptInt(j, w, "column_height", 1, 32, &c.column_height));
  RETURN_IF_ERROR(ju::OptInt(j, w, "num_agents", 1, 255, &c.num_agents));
  RETURN_IF_ERROR(ju::OptInt(j, w, "sensor_range", 0, 5, &c.sensor_range));
  RETURN_IF_ERROR(
      ju::OptInt(j, w, "request_queue_size", 1, kBig, &c.request_queue_size));
  RETURN_IF_ERROR(ju::OptInt(j, w, "time_limit", 1, kBig, &c.time_limit));
  RETURN_IF_ERROR(c.Validate());
  return c;
}

bool RwareConfig::operator==(const RwareConfig& o) const {
  return shelf_rows == o.shelf_rows && shelf_columns == o.shelf_columns &&
         column_height == o.column_height && num_agents == o.num_agents &&
         sensor_range == o.sensor_range &&
         request_queue_size == o.request_queue_size &&
         time_limit == o.time_limit;
}

// ------------------------------------------------------------------- env --

absl::StatusOr<std::unique_ptr<RwareEnv>> RwareEnv::Create(
    const RwareConfig& config, uint64_t seed, uint64_t instance) {
  RETURN_IF_ERROR(config.Validate());
  std::unique_ptr<RwareEnv> env(new RwareEnv());
  env->Configure(config);
  env->Seed(seed, instance);
  env->Reset();
  return env;
}

absl::StatusOr<std::unique_ptr<RwareEnv>> RwareEnv::CreateFromJson(
    const nlohmann::json& scenario) {
  if (!scenario.is_object()) return Bad("<scenario>", "an object", &scenario);
  auto it = scenario.find("config");
  if (it == scenario.end()) return Bad("config", "an object", nullptr);
  ASSIGN_OR_RETURN(RwareConfig config, RwareConfig::FromJson(*it));
  ASSIGN_OR_RETURN(std::unique_ptr<RwareEnv> env, Create(config));
  RETURN_IF_ERROR(env->FromJson(scenario));
  return env;
}

void RwareEnv::Configure(const RwareConfig& config) {
  config_ = config;
  rows_ = config.rows();
  cols_ = config.cols();
  pad_ = config.sensor_range;
  stride_ = cols_ + 2 * pad_;
  win_ = 2 * pad_ + 1;
  const int padded = (rows_ + 2 * pad_) * stride_;
  highway_.assign(padded, 0);
  slot_x_.clear();
  slot_y_.clear();
  for (int x = 0; x < rows_; ++x) {
    for (int y = 0; y < cols_; ++y) {
      if (HighwayCell(config, x, y)) {
        highway_[Pad(x, y)] = 1;
      } else {
        slot_x_.push_back(static_cast<int16_t>(x));
        slot_y_.push_back(static_cast<int16_t>(y));
      }
    }
  }
  goals_ = {{{rows_ - 1, cols_ / 2 - 1}, {rows_ - 1, cols_ / 2}}};
  goal_cell_ = {Pad(goals_[0][0], goals_[0][1]),
                Pad(goals_[1][0], goals_[1][1])};
  window_offsets_.clear();
  for (int dx = -pad_; dx <= pad_; ++dx) {
    for (int dy = -pad_; dy <= pad_; ++dy)
      window_offsets_.push_back(dx * stride_ + dy);
  }
  const int n = config.num_agents;
  const int s = static_cast<int>(slot_x_.size());
  agents_.assign(n, RwareAgent{});
  shelves_.assign(s, RwareShelf{});
  queue_.assign(config.request_queue_size, 0);
  in_queue_.assign(s, 0);
  agent_grid_.assign(padded, 0);
  shelf_grid_.assign(padded, 0);
  shelf_cls_.assign(padded, 0);
  mask_.assign(n * kRwareNumActions, 1);
  cls_by_id_.assign(n + 1, 0);
  home_shelf_grid_.assign(padded, 0);
  home_shelf_cls_.assign(padded, 0);
  for (int k = 0; k < s; ++k) {
    home_shelf_grid_[Pad(slot_x_[k], slot_y_[k])] =
        static_cast<uint16_t>(k + 1);
    home_shelf_cls_[Pad(slot_x_[k], slot_y_[k])] = 1;
  }
  scratch_.assign(std::max(rows_ * cols_, s), 0);

  spec_ = EnvSpec{};
  spec_.family = "rware";
  spec_.num_agents = n;
  spec_.obs_dim = config.ObsDim();
  spec_.num_actions = kRwareNumActions;
  spec_.time_limit = config.time_limit;
  spec_.blocks = {ObsBlock{"features", 1, spec_.obs_dim,
                           std::vector<float>(spec_.obs_dim, 0.f)}};
}

void RwareEnv::Seed(uint64_t seed, uint64_t instance) {
  rng_.Seed(seed, instance);
}

void RwareEnv::Reset() {
  // Local pointers throughout: the byte-sized stores could otherwise alias
  // the members and force a reload of each one per iteration.
  const int n = config_.num_agents;
  const int s = num_shelves();
  const int q_size = config_.request_queue_size;
  const int cols = cols_, cells = rows_ * cols_, pad = pad_, stride = stride_;
  int32_t* scratch = scratch_.data();
  RwareAgent* agents = agents_.data();
  RwareShelf* shelves = shelves_.data();
  uint8_t* in_queue = in_queue_.data();
  int32_t* queue = queue_.data();
  const int16_t* slot_x = slot_x_.data();
  const int16_t* slot_y = slot_y_.data();
  // 1. N distinct agent cells, uniformly from all cells (partial Fisher-Yates).
  for (int c = 0; c < cells; ++c) scratch[c] = c;
  for (int i = 0; i < n; ++i) {
    const int j = i + static_cast<int>(rng_.Below(cells - i));
    std::swap(scratch[i], scratch[j]);
    agents[i].x = static_cast<int16_t>(scratch[i] / cols);
    agents[i].y = static_cast<int16_t>(scratch[i] % cols);
    agents[i].carrying = 0;
  }
  // 2. Uniform directions.
  for (int i = 0; i < n; ++i)
    agents[i].dir = static_cast<int8_t>(rng_.Below(4));
  // 3. Q distinct requested shelves.
  for (int k = 0; k < s; ++k) {
    scratch[k] = k;
    shelves[k] = RwareShelf{slot_x[k], slot_y[k], 0};
    in_queue[k] = 0;
  }
  for (int q = 0; q < q_size; ++q) {
    const int j = q + static_cast<int>(rng_.Below(s - q));
    std::swap(scratch[q], scratch[j]);
    queue[q] = scratch[q];
    in_queue[scratch[q]] = 1;
    shelves[scratch[q]].requested = 1;
  }
  // 4. Shelves on their home slots; grid; all-ones mask (nothing carried).
  // What RebuildGridsAndMask would compute, from the home-layout templates.
  step_count_ = 0;
  deliveries_ = 0;
  terminated_ = truncated_ = false;
  std::copy(home_shelf_grid_.begin(), home_shelf_grid_.end(),
            shelf_grid_.begin());
  uint8_t* shelf_cls = shelf_cls_.data();
  std::copy(home_shelf_cls_.begin(), home_shelf_cls_.end(), shelf_cls);
  for (int q = 0; q < q_size; ++q) {
    shelf_cls[(slot_x[queue[q]] + pad) * stride + slot_y[queue[q]] + pad] = 2;
  }
  uint16_t* agent_grid = agent_grid_.data();
  std::fill(agent_grid_.begin(), agent_grid_.end(), 0);
  for (int i = 0; i < n; ++i) {
    agent_grid[(agents[i].x + pad) * stride + agents[i].y + pad] =
        static_cast<uint16_t>(i + 1);
  }
  std::fill(mask_.begin(), mask_.end(), uint8_t{1});
}

void RwareEnv::RebuildGridsAndMask() {
  std::fill(agent_grid_.begin(), agent_grid_.end(), 0);
  std::fill(shelf_grid_.begin(), shelf_grid_.end(), 0);
  for (int k = 0; k < num_shelves(); ++k) {
    shelf_grid_[Pad(shelves_[k].x, shelves_[k].y)] =
        static_cast<uint16_t>(k + 1);
  }
  for (int i = 0; i < num_agents(); ++i) {
    agent_grid_[Pad(agents_[i].x, agents_[i].y)] = static_cast<uint16_t>(i + 1);
  }
  RebuildShelfClasses();
  ComputeMask();
}

void RwareEnv::RebuildShelfClasses() {
  for (size_t c = 0; c < shelf_grid_.size(); ++c) {
    const int sid = shelf_grid_[c];
    shelf_cls_[c] =
        static_cast<uint8_t>(sid == 0 ? 0 : 1 + shelves_[sid - 1].requested);
  }
}

void RwareEnv::ComputeMask() {
  const int n = config_.num_agents;
  for (int i = 0; i < n; ++i) {
    const RwareAgent& a = agents_[i];
    uint8_t* m = &mask_[i * kRwareNumActions];
    m[0] = m[2] = m[3] = m[4] = 1;
    uint8_t fwd = 1;
    if (a.carrying) {
      const int nx = a.x + kRwareDx[a.dir], ny = a.y + kRwareDy[a.dir];
      if (nx >= 0 && nx < rows_ && ny >= 0 && ny < cols_ &&
          shelf_grid_[Pad(nx, ny)] != 0) {
        fwd = 0;
      }
    }
    m[1] = fwd;
  }
}

bool RwareEnv::IsGoal(int x, int y) const {
  return (x == goals_[0][0] && y == goals_[0][1]) ||
         (x == goals_[1][0] && y == goals_[1][1]);
}

void RwareEnv::Step(absl::Span<const int32_t> actions,
                    absl::Span<float> rewards, StepResult* result) {
  const int n = config_.num_agents;
  if (terminated_ || truncated_) {
    // Terminal until Reset(): nothing moves and nothing is paid.
    for (int i = 0; i < n; ++i) rewards[i] = 0.f;
    result->team_reward = 0.f;
    result->terminated = terminated_;
    result->truncated = truncated_;
    return;
  }
  // 1-2. Mask filtering and the sequential update, in index order. Local
  // pointers: the byte-sized stores could otherwise alias the members and
  // force a reload of each one per agent.
  RwareAgent* agents = agents_.data();
  uint16_t* agent_grid = agent_grid_.data();
  uint16_t* shelf_grid = shelf_grid_.data();
  uint8_t* shelf_cls = shelf_cls_.data();
  RwareShelf* shelves = shelves_.data();
  const uint8_t* highway = highway_.data();
  const uint8_t* mask = mask_.data();
  const int rows = rows_, cols = cols_, pad = pad_, stride = stride_;
  for (int i = 0; i < n; ++i) {
    int a = actions[i];
    if (a < 0 || a >= kRwareNumActions || !mask[i * kRwareNumActions + a])
      a = kRwareNoop;
    RwareAgent& ag = agents[i];
    const int cell = (ag.x + pad) * stride + (ag.y + pad);
    switch (a) {
      case kRwareForward: {
        const int nx = std::clamp(ag.x + kRwareDx[ag.dir], 0, rows - 1);
        const int ny = std::clamp(ag.y + kRwareDy[ag.dir], 0, cols - 1);
        const int ncell = (nx + pad) * stride + (ny + pad);
        agent_grid[cell] = 0;
        agent_grid[ncell] = static_cast<uint16_t>(i + 1);
        if (ag.carrying) {
          const uint16_t sid = shelf_grid[cell];
          shelf_grid[cell] = 0;
          shelf_grid[ncell] = sid;
          const uint8_t cls = shelf_cls[cell];
          shelf_cls[cell] = 0;
          shelf_cls[ncell] = cls;  // after clearing: ncell == cell at a wall
          // A carried shelf is always under its agent unless a collision
          // already happened earlier in this step (terminal anyway).
          if (sid != 0) {
            shelves[sid - 1].x = static_cast<int16_t>(nx);
            shelves[sid - 1].y = static_cast<int16_t>(ny);
          }
        }
        ag.x = static_cast<int16_t>(nx);
        ag.y = static_cast<int16_t>(ny);
        break;
      }
      case kRwareLeft:
        ag.dir = static_cast<int8_t>((ag.dir + 3) & 3);
        break;
      case kRwareRight:
        ag.dir = static_cast<int8_t>((ag.dir + 1) & 3);
        break;
      default:
        if (a == kRwareToggleLoad && !ag.carrying) {
          if (shelf_grid[cell] != 0) ag.carrying = 1;
        } else if (!highway[cell]) {
          ag.carrying =
              0;  // NOOP or TOGGLE while carrying: drop on a shelf slot
        }
        break;
    }
  }
  // 3. Collision: some agent's own cell does not hold its id.
  bool collision = false;
  for (int i = 0; i < n; ++i) {
    collision |=
        agent_grid[(agents[i].x + pad) * stride + agents[i].y + pad] != i + 1;
  }
  // 4. Deliveries, goal by goal.
  float reward = 0.f;
  const int num_candidates = num_shelves() - config_.request_queue_size;
  for (int g = 0; g < 2; ++g) {
    const int s = static_cast<int>(shelf_grid_[goal_cell_[g]]) - 1;
    if (s < 0 || !in_queue_[s]) continue;
    reward += 1.f;
    ++deliveries_;
    // Uniform draw among the shelves not in the queue (the delivered one is
    // still in it, so it is excluded).
    int pick = static_cast<int>(rng_.Below(num_candidates));
    int fresh = 0;
    for (;; ++fresh) {
      if (!in_queue_[fresh] && pick-- == 0) break;
    }
    for (int q = 0; q < config_.request_queue_size; ++q) {
      if (queue_[q] == s) {
        queue_[q] = fresh;
        break;
      }
    }
    in_queue_[s] = 0;
    in_queue_[fresh] = 1;
    shelves_[s].requested = 0;
    shelves_[fresh].requested = 1;
    // Without a collision every shelf stands where its position says.
    shelf_cls_[Pad(shelves_[s].x, shelves_[s].y)] = 1;
    shelf_cls_[Pad(shelves_[fresh].x, shelves_[fresh].y)] = 2;
  }
  if (collision && reward > 0.f)
    RebuildShelfClasses();  // positions may be stale
  // 5. Episode end.
  ++step_count_;
  terminated_ = collision;
  truncated_ = !collision && step_count_ >= config_.time_limit;
  for (int i = 0; i < n; ++i) rewards[i] = reward;
  result->team_reward = reward;
  result->terminated = terminated_;
  result->truncated = truncated_;
  // 6. Mask for the next step.
  ComputeMask();
}

void RwareEnv::WriteObservations(absl::Span<float> out) const {
  const int offset = 0;
  WritePaddedObservations(out.data(), spec_.obs_dim, &offset);
}

namespace {

// Feature rows by class: agent cell (0 empty, 1 + dir) and shelf cell
// (0 none, 1 shelf, 2 requested shelf).
constexpr float kAgentRow[5][5] = {{0, 0, 0, 0, 0},
                                   {1, 1, 0, 0, 0},
                                   {1, 0, 1, 0, 0},
                                   {1, 0, 0, 1, 0},
                                   {1, 0, 0, 0, 1}};
constexpr float kShelfRow[3][2] = {{0, 0}, {1, 0}, {1, 1}};
constexpr float kDirRow[4][4] = {
    {1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0}, {0, 0, 0, 1}};

// The shelf and agent parts of one row for a window of kS2 cells (kS2 = 0:
// the size is only known at run time, `s2`). Every array is a local
// pointer: the memcpy stores could otherwise alias the env's members and
// force a reload of each one per cell.
template <int kS2>
inline void WriteWindow(float* o, int cell, int self_id, int s2,
                        const int32_t* offsets, const uint8_t* shelf_cls,
                        const uint16_t* agent_grid, const uint8_t* cls_by_id) {
  const int n2 = kS2 > 0 ? kS2 : s2;
  const int centre = n2 / 2;
  const int agent_slots = n2 - 1;
  // Shelves in the window, centre included.
  float* sh = o + 8 + 5 * agent_slots;
  for (int w = 0; w < n2; ++w) {
    std::memcpy(sh + 2 * w, kShelfRow[shelf_cls[cell + offsets[w]]],
                sizeof(kShelfRow[0]));
  }
  // Other agents in the window, skipping the cell that holds self_id.
  float* ag = o + 8;
  // Branch-free (dense teams make `id == 0` unpredictable).
  auto cls_at = [&](int w) { return cls_by_id[agent_grid[cell + offsets[w]]]; };
  if (agent_grid[cell] == self_id) {
    // Normal case: the own id is at the centre and nowhere else.
    for (int w = 0; w < centre; ++w) {
      std::memcpy(ag + 5 * w, kAgentRow[cls_at(w)], sizeof(kAgentRow[0]));
    }
    for (int w = centre + 1; w < n2; ++w) {
      std::memcpy(ag + 5 * (w - 1), kAgentRow[cls_at(w)], sizeof(kAgentRow[0]));
    }
  } else if (agent_slots > 0) {
    // After a collision the own id may be gone: every window cell is then
    // written in order and the last write index is clamped (upstream).
    int k = 0;
    for (int w = 0; w < n2; ++w) {
      if (agent_grid[cell + offsets[w]] == self_id) continue;
      const int slot = k < agent_slots ? k : agent_slots - 1;
      std::memcpy(ag + 5 * slot, kAgentRow[cls_at(w)], sizeof(kAgentRow[0]));
      ++k;
    }
  }
}

}  // namespace

void RwareEnv::WritePaddedObservations(float* out, size_t row_stride,
                                       const int* block_offsets) const {
  const int n = config_.num_agents;
  const int s2 = win_ * win_;
  const int32_t* offsets = window_offsets_.data();
  const uint8_t* shelf_cls = shelf_cls_.data();
  const uint8_t* highway = highway_.data();
  const uint16_t* agent_grid = agent_grid_.data();
  const RwareAgent* agents = agents_.data();
  // Agent class by AGENT channel value: 0 empty, else 1 + direction.
  uint8_t* cls_by_id = cls_by_id_.data();
  cls_by_id[0] = 0;
  for (int i = 0; i < n; ++i)
    cls_by_id[i + 1] = static_cast<uint8_t>(1 + agents[i].dir);
  const int pad = pad_, stride = stride_;
  float* o = out + block_offsets[0];
  for (int i = 0; i < n; ++i, o += row_stride) {
    const RwareAgent& a = agents[i];
    const int cell = (a.x + pad) * stride + (a.y + pad);
    o[0] = a.x;
    o[1] = a.y;
    o[2] = a.carrying;
    std::memcpy(o + 3, kDirRow[a.dir], sizeof(kDirRow[0]));
    o[7] = highway[cell];
    if (s2 == 9) {  // sensor range 1: every paper task
      WriteWindow<9>(o, cell, i + 1, s2, offsets, shelf_cls, agent_grid,
                     cls_by_id);
    } else {
      WriteWindow<0>(o, cell, i + 1, s2, offsets, shelf_cls, agent_grid,
                     cls_by_id);
    }
  }
}

void RwareEnv::WriteActionMasks(absl::Span<uint8_t> out) const {
  std::memcpy(out.data(), mask_.data(), mask_.size());
}

EpisodeInfo RwareEnv::episode_info() const {
  EpisodeInfo info;
  info.deliveries = deliveries_;
  return info;
}

std::unique_ptr<Env> RwareEnv::Clone() const {
  return std::make_unique<RwareEnv>(*this);
}

// ------------------------------------------------------------------ JSON --

nlohmann::json RwareEnv::ToJson() const {
  json agents = json::array();
  for (const RwareAgent& a : agents_) {
    agents.push_back(
        {{"pos", {a.x, a.y}}, {"dir", a.dir}, {"carrying", a.carrying != 0}});
  }
  json shelves = json::array();
  for (const RwareShelf& s : shelves_) {
    shelves.push_back({{"pos", {s.x, s.y}}, {"requested", s.requested != 0}});
  }
  json state{{"step_count", step_count_},     {"deliveries", deliveries_},
             {"terminated", terminated_},     {"agents", std::move(agents)},
             {"shelves", std::move(shelves)}, {"request_queue", queue_}};
  return json{{"family", "rware"},
              {"config", config_.ToJson()},
              {"state", std::move(state)},
              {"rng", rng_.SerializeState()}};
}

absl::Status RwareEnv::FromJson(const nlohmann::json& scenario) {
  RETURN_IF_ERROR(ju::CheckKeys(scenario, "",
                                {"family", "task", "config", "state", "rng"}));
  auto fam = scenario.find("family");
  if (fam != scenario.end() &&
      !(fam->is_string() && fam->get<std::string>() == "rware")) {
    return Bad("family", "\"rware\"", &*fam);
  }
  auto task = scenario.find("task");
  if (task != scenario.end() && !task->is_string())
    return Bad("task", "a string", &*task);
  auto cfg = scenario.find("config");
  if (cfg != scenario.end()) {
    ASSIGN_OR_RETURN(RwareConfig config, RwareConfig::FromJson(*cfg));
    if (!(config == config_)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "field 'config': expected this env's config ",
          config_.ToJson().dump(), ", got ", cfg->dump(),
          " (create a new env with RwareEnv::CreateFromJson to change it)"));
    }
  }
  auto st = scenario.find("state");
  if (st == scenario.end()) return Bad("state", "an object", nullptr);
  auto rng = scenario.find("rng");
  return LoadState(*st, rng == scenario.end() ? nullptr : &*rng);
}

absl::Status RwareEnv::LoadState(const nlohmann::json& st,
                                 const nlohmann::json* rng_json) {
  const std::string w = "state";
  RETURN_IF_ERROR(ju::CheckKeys(st, w,
                                {"step_count", "deliveries", "terminated",
                                 "agents", "shelves", "request_queue"}));
  RwareEnv next(*this);  // built aside: on error *this is unchanged
  const int n = num_agents(), s = num_shelves(), q = config_.request_queue_size;
  RETURN_IF_ERROR(ju::GetInt(st, w, "step_count", 0, config_.time_limit,
                             &next.step_count_));
  next.deliveries_ = 0;
  RETURN_IF_ERROR(
      ju::OptInt(st, w, "deliveries", 0, 1 << 30, &next.deliveries_));
  bool terminated = false;
  RETURN_IF_ERROR(ju::OptBool(st, w, "terminated", &terminated));

  const json* agents = nullptr;
  RETURN_IF_ERROR(ju::GetArray(st, w, "agents", n, &agents));
  for (int i = 0; i < n; ++i) {
    const std::string where = ju::IndexPath("state.agents", i);
    const json& a = (*agents)[i];
    RETURN_IF_ERROR(ju::CheckKeys(a, where, {"pos", "dir", "carrying"}));
    int x = 0, y = 0, dir = 0;
    bool carrying = false;
    RETURN_IF_ERROR(ReadPos(a, where, rows_, cols_, &x, &y));
    RETURN_IF_ERROR(ju::GetInt(a, where, "dir", 0, 3, &dir));
    RETURN_IF_ERROR(ju::OptBool(a, where, "carrying", &carrying));
    next.agents_[i] =
        RwareAgent{static_cast<int16_t>(x), static_cast<int16_t>(y),
                   static_cast<int8_t>(dir), static_cast<int8_t>(carrying)};
  }

  const json* queue = nullptr;
  RETURN_IF_ERROR(ju::GetArray(st, w, "request_queue", q, &queue));
  std::fill(next.in_queue_.begin(), next.in_queue_.end(), 0);
  for (int j = 0; j < q; ++j) {
    const std::string where = ju::IndexPath("state.request_queue", j);
    const json& v = (*queue)[j];
    const std::string expected = absl::StrCat("a shelf id in [0, ", s - 1, "]");
    if (!v.is_number_integer() || v.get<int64_t>() < 0 ||
        v.get<int64_t>() >= s) {
      return Bad(where, expected, &v);
    }
    const int id = v.get<int>();
    if (next.in_queue_[id]) {
      return Bad(where,
                 "a shelf id not already in the queue (ids must be distinct)",
                 &v);
    }
    next.queue_[j] = id;
    next.in_queue_[id] = 1;
  }

  if (st.contains("shelves")) {
    const json* shelves = nullptr;
    RETURN_IF_ERROR(ju::GetArray(st, w, "shelves", s, &shelves));
    for (int k = 0; k < s; ++k) {
      const std::string where = ju::IndexPath("state.shelves", k);
      const json& sh = (*shelves)[k];
      RETURN_IF_ERROR(ju::CheckKeys(sh, where, {"pos", "requested"}));
      int x = 0, y = 0;
      RETURN_IF_ERROR(ReadPos(sh, where, rows_, cols_, &x, &y));
      bool requested = next.in_queue_[k] != 0;
      RETURN_IF_ERROR(ju::OptBool(sh, where, "requested", &requested));
      if (requested != (next.in_queue_[k] != 0)) {
        return Bad(
            ju::FieldPath(where, "requested"),
            absl::StrCat(
                next.in_queue_[k] ? "true" : "false",
                " (a shelf is requested iff its id is in state.request_queue)"),
            &sh["requested"]);
      }
      next.shelves_[k] =
          RwareShelf{static_cast<int16_t>(x), static_cast<int16_t>(y),
                     static_cast<int8_t>(requested)};
    }
  } else {
    for (int k = 0; k < s; ++k) {
      next.shelves_[k] = RwareShelf{slot_x_[k], slot_y_[k],
                                    static_cast<int8_t>(next.in_queue_[k])};
    }
  }

  // Consistency: distinct shelf cells; a shelf on a highway only under a
  // carrying agent; a carrying agent stands on a shelf; distinct agent cells
  // unless this is a collision (terminal) state.
  std::vector<int> shelf_at(rows_ * cols_, -1), agent_at(rows_ * cols_, -1);
  for (int k = 0; k < s; ++k) {
    const int c = next.shelves_[k].x * cols_ + next.shelves_[k].y;
    if (shelf_at[c] >= 0) {
      return Bad(ju::FieldPath(ju::IndexPath("state.shelves", k), "pos"),
                 absl::StrCat("a cell not holding shelf ", shelf_at[c]),
                 &st["shelves"][k]["pos"]);
    }
    shelf_at[c] = k;
  }
  for (int i = 0; i < n; ++i) {
    const RwareAgent& a = next.agents_[i];
    const int c = a.x * cols_ + a.y;
    if (agent_at[c] >= 0 && !terminated) {
      return Bad(
          ju::FieldPath(ju::IndexPath("state.agents", i), "pos"),
          absl::StrCat("a cell not occupied by agent ", agent_at[c],
                       " (only a terminated state may hold a collision)"),
          &(*agents)[i]["pos"]);
    }
    agent_at[c] = i;
    if (a.carrying && shelf_at[c] < 0) {
      return Bad(ju::FieldPath(ju::IndexPath("state.agents", i), "carrying"),
                 "false (no shelf stands at the agent's cell)",
                 &(*agents)[i]["carrying"]);
    }
  }
  for (int k = 0; k < s; ++k) {
    const RwareShelf& sh = next.shelves_[k];
    const int c = sh.x * cols_ + sh.y;
    if (IsHighway(sh.x, sh.y) &&
        (agent_at[c] < 0 || !next.agents_[agent_at[c]].carrying)) {
      return Bad(
          ju::FieldPath(ju::IndexPath("state.shelves", k), "pos"),
          "a shelf slot (a shelf stands on a highway cell only while carried)",
          &st["shelves"][k]["pos"]);
    }
  }
  if (rng_json != nullptr) {
    if (!rng_json->is_string())
      return Bad("rng", "a string from Rng::SerializeState", rng_json);
    absl::Status status = next.rng_.RestoreState(rng_json->get<std::string>());
    if (!status.ok()) return Annotate(status, "field 'rng'");
  }
  next.terminated_ = terminated;
  next.truncated_ = !terminated && next.step_count_ >= config_.time_limit;
  next.RebuildGridsAndMask();
  *this = std::move(next);
  return absl::OkStatus();
}

// ---------------------------------------------------------------- render --

std::string RwareEnv::Render() const {
  // Two characters per cell: the agent (direction arrow, lower-case letter
  // when carrying: u r d l) and the cell ('#' shelf, '*' requested shelf,
  // 'G' goal, '.' highway, ' ' empty slot).
  static constexpr char kArrow[4] = {'^', '>', 'v', '<'};
  static constexpr char kCarry[4] = {'u', 'r', 'd', 'l'};
  std::string out =
      absl::StrCat("rware ", rows_, "x", cols_, " step ", step_count_, "/",
                   config_.time_limit, " deliveries ", deliveries_,
                   terminated_ ? " TERMINATED (collision)" : "",
                   truncated_ ? " TRUNCATED (time limit)" : "", "\n");
  for (int x = 0; x < rows_; ++x) {
    for (int y = 0; y < cols_; ++y) {
      const int id = AgentAt(x, y);
      const int sid = ShelfAt(x, y);
      char a = ' ';
      if (id >= 0)
        a = agents_[id].carrying ? kCarry[agents_[id].dir]
                                 : kArrow[agents_[id].dir];
      char c = IsHighway(x, y) ? '.' : ' ';
      if (IsGoal(x, y)) c = 'G';
      if (sid >= 0) c = shelves_[sid].requested ? '*' : '#';
      out += a;
      out += c;
    }
    out += '\n';
  }
  absl::StrAppend(&out, "queue:");
  for (int s : queue_) absl::StrAppend(&out, " ", s);
  out += '\n';
  return out;
}

}  // namespace mtmarl::envs
