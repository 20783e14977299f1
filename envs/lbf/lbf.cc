#include "envs/lbf/lbf.h"

#include <algorithm>
#include <cstdlib>
#include <cstring>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "common/status_macros.h"
#include "envs/core/canvas.h"
#include "envs/core/json_util.h"

namespace mtmarl::envs::lbf {
namespace {

using nlohmann::json;

constexpr int kMaxSide = 1024;
constexpr int kMaxEntities = 4096;
constexpr int kMaxLevel = 1 << 20;

absl::Status ConfigError(const std::string& msg) {
  return absl::InvalidArgumentError(absl::StrCat("LBF config: ", msg));
}

}  // namespace

absl::Status ValidateLbfConfig(const LbfConfig& c) {
  if (c.grid_size < 1 || c.grid_size > kMaxSide) {
    return ConfigError(absl::StrCat("grid_size must be in [1, ", kMaxSide,
                                    "], got ", c.grid_size));
  }
  if (c.num_agents < 1 || c.num_agents > kMaxEntities) {
    return ConfigError(
        absl::StrCat("num_agents must be >= 1, got ", c.num_agents));
  }
  if (c.num_food < 1 || c.num_food > kMaxEntities) {
    return ConfigError(absl::StrCat("num_food must be >= 1, got ", c.num_food));
  }
  if (c.fov < 1 || c.fov > c.grid_size) {
    return ConfigError(absl::StrCat(
        "fov must be in [1, grid_size=", c.grid_size, "], got ", c.fov));
  }
  if (c.max_agent_level < 1 || c.max_agent_level > kMaxLevel) {
    return ConfigError(
        absl::StrCat("max_agent_level must be >= 1, got ", c.max_agent_level));
  }
  if (c.time_limit < 1) {
    return ConfigError(
        absl::StrCat("time_limit must be >= 1, got ", c.time_limit));
  }
  if (static_cast<int64_t>(c.grid_size) * c.grid_size <
      c.num_agents + c.num_food) {
    return ConfigError(absl::StrCat("grid ", c.grid_size, "x", c.grid_size,
                                    " cannot hold ", c.num_agents,
                                    " agents and ", c.num_food, " foods"));
  }
  if (!(c.penalty >= 0.0)) return ConfigError("penalty must be >= 0");
  return absl::OkStatus();
}

absl::Status CheckLbfGenerator(const LbfConfig& c) {
  RETURN_IF_ERROR(ValidateLbfConfig(c));
  if (c.grid_size < 5)
    return ConfigError(
        absl::StrCat("grid_size must be >= 5, got ", c.grid_size));
  if (c.max_agent_level < 2) {
    return ConfigError(
        absl::StrCat("max_agent_level must be >= 2, got ", c.max_agent_level));
  }
  const int64_t interior =
      static_cast<int64_t>(c.grid_size - 2) * (c.grid_size - 2);
  if (!(interior - c.num_agents > 5 * static_cast<int64_t>(c.num_food))) {
    return ConfigError(
        absl::StrCat("(grid_size-2)^2 - num_agents must exceed 5*num_food (",
                     interior - c.num_agents, " <= ", 5 * c.num_food, ")"));
  }
  return absl::OkStatus();
}

json LbfConfigToJson(const LbfConfig& c) {
  json j{{"grid_size", c.grid_size},
         {"num_agents", c.num_agents},
         {"num_food", c.num_food},
         {"fov", c.fov},
         {"max_agent_level", c.max_agent_level},
         {"force_coop", c.force_coop},
         {"time_limit", c.time_limit},
         {"normalize_reward", c.normalize_reward},
         {"penalty", c.penalty}};
  // Written only when on, so the paper tasks' config JSON is unchanged.
  if (c.grid_observation) j["grid_observation"] = true;
  return j;
}

absl::StatusOr<LbfConfig> LbfConfigFromJson(const json& j,
                                            const std::string& where) {
  namespace ju = json_util;
  LbfConfig c;
  RETURN_IF_ERROR(
      ju::CheckKeys(j, where,
                    {"grid_size", "num_agents", "num_food", "fov",
                     "max_agent_level", "force_coop", "time_limit",
                     "normalize_reward", "penalty", "grid_observation"}));
  RETURN_IF_ERROR(ju::OptInt(j, where, "grid_size", 1, kMaxSide, &c.grid_size));
  RETURN_IF_ERROR(
      ju::OptInt(j, where, "num_agents", 1, kMaxEntities, &c.num_agents));
  RETURN_IF_ERROR(
      ju::OptInt(j, where, "num_food", 1, kMaxEntities, &c.num_food));
  RETURN_IF_ERROR(ju::OptInt(j, where, "fov", 1, c.grid_size, &c.fov));
  RETURN_IF_ERROR(ju::OptInt(j, where, "max_agent_level", 1, kMaxLevel,
                             &c.max_agent_level));
  RETURN_IF_ERROR(ju::OptBool(j, where, "force_coop", &c.force_coop));
  RETURN_IF_ERROR(
      ju::OptInt(j, where, "time_limit", 1, 1 << 30, &c.time_limit));
  RETURN_IF_ERROR(
      ju::OptBool(j, where, "normalize_reward", &c.normalize_reward));
  RETURN_IF_ERROR(ju::OptDouble(j, where, "penalty", 0.0, 1e9, &c.penalty));
  RETURN_IF_ERROR(
      ju::OptBool(j, where, "grid_observation", &c.grid_observation));
  RETURN_IF_ERROR(ValidateLbfConfig(c));
  return c;
}

namespace {
// Side of the grid observation's square view.
int ViewSide(const LbfConfig& c) { return 2 * c.fov + 1; }
}  // namespace

std::vector<ObsBlock> LbfEnv::Blocks(const LbfConfig& c) {
  if (c.grid_observation) {
    // Pad: a view lying wholly outside the grid (levels -1, no access).
    const int s2 = ViewSide(c) * ViewSide(c);
    std::vector<float> pad(3 * s2, -1.f);
    std::fill(pad.begin() + 2 * s2, pad.end(), 0.f);
    return {ObsBlock{"grid", 1, 3 * s2, std::move(pad)}};
  }
  const std::vector<float> pad = {-1.f, -1.f, 0.f};
  return {ObsBlock{"food", c.num_food, 3, pad}, ObsBlock{"self", 1, 3, pad},
          ObsBlock{"agents", c.num_agents - 1, 3, pad}};
}

EnvSpec LbfEnv::MakeSpec(const LbfConfig& c) {
  EnvSpec spec;
  spec.family = "lbf";
  spec.num_agents = c.num_agents;
  spec.obs_dim = c.grid_observation ? 3 * ViewSide(c) * ViewSide(c)
                                    : 3 * (c.num_food + c.num_agents);
  spec.num_actions = kLbfNumActions;
  spec.time_limit = c.time_limit;
  spec.blocks = Blocks(c);
  return spec;
}

absl::StatusOr<std::unique_ptr<LbfEnv>> LbfEnv::Create(const LbfConfig& config,
                                                       uint64_t seed,
                                                       uint64_t instance) {
  RETURN_IF_ERROR(CheckLbfGenerator(config));
  auto env = std::make_unique<LbfEnv>();
  env->config_ = config;
  env->Resize();
  env->Seed(seed, instance);
  env->Reset();
  return env;
}

absl::StatusOr<std::unique_ptr<LbfEnv>> LbfEnv::CreateFromScenario(
    const json& scenario) {
  auto env = std::make_unique<LbfEnv>();
  RETURN_IF_ERROR(env->FromJson(scenario));
  return env;
}

void LbfEnv::Resize() {
  spec_ = MakeSpec(config_);
  const int p = config_.num_agents, f = config_.num_food,
            g2 = config_.grid_size * config_.grid_size;
  agents_.assign(p, LbfAgent());
  foods_.assign(f, LbfFood());
  const int w = config_.grid_size + 2;
  occ_.assign(static_cast<size_t>(w) * w, 0);
  delta_[kNoop] = 0;
  delta_[kUp] = -w;
  delta_[kDown] = w;
  delta_[kLeft] = -1;
  delta_[kRight] = 1;
  delta_[kLoad] = 0;
  target_.assign(p, 0);
  clash_.assign(p, 0);
  claim_.assign(static_cast<size_t>(w) * w, 0);
  loader_at_.assign(static_cast<size_t>(w) * w, 0);
  cells_.assign(g2, 0);
  avail_.assign(g2, 0);
  levels_.assign(p, 0);
  reward_acc_.assign(p, 0.0);
  ent_row_.assign(f + p, 0);
  ent_col_.assign(f + p, 0);
  ent_level_.assign(f + p, 0);
}

void LbfEnv::RebuildCaches() {
  const int g = config_.grid_size;
  ClearOccupancy();
  total_food_level_ = 0;
  bool all_eaten = true;
  for (const LbfFood& f : foods_) {
    total_food_level_ += f.level;
    if (!f.eaten) {
      occ_[Idx(f.row, f.col)] = 2;
      all_eaten = false;
    }
  }
  for (const LbfAgent& a : agents_) occ_[Idx(a.row, a.col)] = 1;
  terminated_ = all_eaten;
  truncated_ = !terminated_ && step_count_ >= config_.time_limit;
  done_ = terminated_ || truncated_;
}

void LbfEnv::Reset() {
  const int g = config_.grid_size, p = config_.num_agents,
            nf = config_.num_food;
  const int g2 = g * g;
  // 1. Food cells: interior mask, remove the chosen cell and its 4-neighbours.
  std::fill(avail_.begin(), avail_.end(), uint8_t{0});
  for (int r = 1; r < g - 1; ++r) {
    for (int c = 1; c < g - 1; ++c) avail_[r * g + c] = 1;
  }
  ClearOccupancy();
  // Available cells are counted, not listed: the draw picks the pick-th
  // available cell in index order, as a list of them would.
  int navail = g > 2 ? (g - 2) * (g - 2) : 0;
  auto take = [&](int c) {
    navail -= avail_[c];
    avail_[c] = 0;
  };
  for (int k = 0; k < nf; ++k) {
    int cell = -1;
    if (navail > 0) {
      uint64_t pick = rng_.Below(navail);
      const uint8_t* a = avail_.data();
      int i = 0;
      // Eight cells at a time: the bytes are 0/1, so the multiply sums them
      // into the top byte.
      for (; i + 8 <= g2; i += 8) {
        uint64_t x;
        std::memcpy(&x, a + i, 8);
        const uint64_t count = (x * 0x0101010101010101ull) >> 56;
        if (pick < count) break;
        pick -= count;
      }
      for (;; ++i) {
        if (a[i] && pick-- == 0) break;
      }
      cell = i;
    }
    if (cell < 0) {
      int n = 0;
      // Only for hand-placed configs outside the generator's checks: fall
      // back to any interior food-free cell, then to any food-free cell.
      for (int pass = 0; pass < 2 && n == 0; ++pass) {
        for (int i = 0; i < g2; ++i) {
          const int r = i / g, c = i % g;
          const bool interior = r > 0 && c > 0 && r < g - 1 && c < g - 1;
          if (occ_[Idx(r, c)] == 0 && (pass == 1 || interior)) cells_[n++] = i;
        }
      }
      cell = cells_[rng_.Below(n)];
    }
    foods_[k].row = cell / g;
    foods_[k].col = cell % g;
    foods_[k].eaten = false;
    occ_[Idx(cell / g, cell % g)] = 2;
    take(cell);
    if (cell - 1 >= 0) take(cell - 1);
    if (cell + 1 < g2) take(cell + 1);
    if (cell - g >= 0) take(cell - g);
    if (cell + g < g2) take(cell + g);
  }
  // 2. Agent cells: P distinct food-free cells (border allowed).
  int n = 0;
  for (int r = 0; r < g; ++r) {
    const uint8_t* occ_row = occ_.data() + Idx(r, 0);
    for (int c = 0; c < g; ++c) {
      if (occ_row[c] == 0) cells_[n++] = r * g + c;
    }
  }
  for (int i = 0; i < p; ++i) {
    const int j = i + static_cast<int>(rng_.Below(n - i));
    std::swap(cells_[i], cells_[j]);
    agents_[i].row = cells_[i] / g;
    agents_[i].col = cells_[i] % g;
    agents_[i].loading = false;
  }
  // 3. Agent levels.
  for (int i = 0; i < p; ++i) {
    agents_[i].level =
        static_cast<int>(rng_.UniformInt(1, config_.max_agent_level));
    levels_[i] = agents_[i].level;
  }
  // 4. Food level bound: sum of the min(3, P) smallest agent levels.
  const int k = std::min(3, p);
  std::partial_sort(levels_.begin(), levels_.begin() + k, levels_.end());
  int bound = 0;
  for (int i = 0; i < k; ++i) bound += levels_[i];
  // 5. Food levels.
  for (int f = 0; f < nf; ++f) {
    foods_[f].level = config_.force_coop
                          ? bound
                          : static_cast<int>(rng_.UniformInt(1, bound));
  }
  step_count_ = 0;
  RebuildCaches();
}

void LbfEnv::Step(absl::Span<const int32_t> actions, absl::Span<float> rewards,
                  StepResult* result) {
  const int g = config_.grid_size, p = config_.num_agents;
  if (done_) {
    std::fill(rewards.begin(), rewards.begin() + p, 0.f);
    result->team_reward = 0.f;
    result->terminated = terminated_;
    result->truncated = truncated_;
    return;
  }
  // 1. Proposed moves from start-of-step positions: cancelled when out of
  // bounds or onto a cell holding an agent or uneaten food (occ_ != 0).
  // claim_ counts the movers per target cell.
  int movers = 0;
  for (int i = 0; i < p; ++i) {
    const LbfAgent& a = agents_[i];
    // Out-of-range actions (a REQUIRES violation) act as NOOP, never UB.
    const int act =
        static_cast<uint32_t>(actions[i]) < kLbfNumActions ? actions[i] : kNoop;
    // NOOP/LOAD target the agent's own cell (occ_ = 1), so never "move".
    const int t = Idx(a.row, a.col) + delta_[act];
    const bool move = occ_[t] == 0;
    target_[i] = t;
    clash_[i] = move;  // here: 1 = proposes a valid move
    claim_[t] += move;
    movers += move;
  }
  // 2. Collisions: movers sharing a target all keep their cells (only movers
  // can clash: a mover never targets an occupied cell). A winner's new cell
  // was free and its old cell is no one's target, so occ_ updates in place.
  if (movers > 0) {
    for (int i = 0; i < p; ++i) {
      const int t = target_[i];
      if (clash_[i] && claim_[t] == 1) {
        LbfAgent& a = agents_[i];
        occ_[Idx(a.row, a.col)] = 0;
        occ_[t] = 1;
        a.row += kLbfActionRowDelta[actions[i]];
        a.col += kLbfActionColDelta[actions[i]];
      }
    }
    for (int i = 0; i < p; ++i) claim_[target_[i]] = 0;
  }
  int loaders = 0;
  for (int i = 0; i < p; ++i) {
    LbfAgent& a = agents_[i];
    // 3. Loading flag, rewritten every step.
    a.loading = actions[i] == kLoad;
    loaders += a.loading;
  }
  if (loaders == 0) {
    // Nothing can be eaten or penalised: all rewards are 0 (fast path).
    std::fill(rewards.begin(), rewards.begin() + p, 0.f);
    ++step_count_;
    truncated_ =
        step_count_ >= config_.time_limit;  // not terminated: food is left
    done_ = truncated_;
    result->team_reward = 0.f;
    result->terminated = false;
    result->truncated = truncated_;
    return;
  }
  std::fill(reward_acc_.begin(), reward_acc_.end(), 0.0);
  // 4-5. Eating and rewards. The loaders adjacent to a food are found through
  // loader_at_ (index + 1 of the loading agent on a cell) in its 4
  // neighbours: O(F + P) instead of a scan of every agent per food. Each
  // agent still receives its shares in food order (same double sums).
  int32_t* loader_at = loader_at_.data();
  for (int i = 0; i < p; ++i) {
    const LbfAgent& a = agents_[i];
    if (a.loading) loader_at[Idx(a.row, a.col)] = i + 1;
  }
  const int w = g + 2;
  bool all_eaten = true;
  for (LbfFood& f : foods_) {
    if (f.eaten) continue;
    const int cell = Idx(f.row, f.col);
    const int near[4] = {loader_at[cell - w], loader_at[cell + w],
                         loader_at[cell - 1], loader_at[cell + 1]};
    int s = 0;
    for (const int id : near) {
      if (id != 0) s += agents_[id - 1].level;
    }
    const bool eaten_now = s >= f.level;
    const bool failed = s > 0 && s < f.level;
    if (eaten_now) {
      f.eaten = true;
      occ_[cell] = 0;
      for (const int id : near) {
        if (id == 0) continue;
        double v = static_cast<double>(agents_[id - 1].level) * f.level;
        if (config_.normalize_reward) v /= s;
        reward_acc_[id - 1] += v;
      }
    } else {
      all_eaten = false;
      if (failed && config_.penalty > 0.0) {
        const double v =
            config_.normalize_reward ? config_.penalty / s : config_.penalty;
        for (int i = 0; i < p; ++i) reward_acc_[i] -= v;
      }
    }
  }
  for (int i = 0; i < p; ++i) {
    const LbfAgent& a = agents_[i];
    if (a.loading) loader_at[Idx(a.row, a.col)] = 0;
  }
  float team = 0.f;
  const double scale = (config_.normalize_reward && total_food_level_ > 0)
                           ? 1.0 / total_food_level_
                           : 1.0;
  for (int i = 0; i < p; ++i) {
    rewards[i] = static_cast<float>(reward_acc_[i] * scale);
    team += rewards[i];
  }
  // 6-7. Counters and end flags.
  ++step_count_;
  terminated_ = all_eaten;
  truncated_ = !terminated_ && step_count_ >= config_.time_limit;
  done_ = terminated_ || truncated_;
  result->team_reward = team;
  result->terminated = terminated_;
  result->truncated = truncated_;
}

namespace {

// Added to an eaten food's row in the observation scratch: never in view.
constexpr int32_t kFarRow = -(1 << 24);

// Writes `count` entities (struct of arrays) as (row, col, level) triplets
// seen by an agent at (mr, mc) with view radius `fov` and window origin
// (r0, c0): (row - r0, col - c0, level) when |row - mr| <= fov and
// |col - mc| <= fov, else (-1, -1, 0). Four entities at a time with SSE2
// (integer selects, exact int -> float conversion), the rest scalar; both
// give the same bits.
inline void WriteEntities(const int32_t* row, const int32_t* col,
                          const int32_t* level, int count, int mr, int mc,
                          int fov, int r0, int c0, float* o) {
  int e = 0;
#if defined(__SSE2__)
  const __m128i vmr = _mm_set1_epi32(mr), vmc = _mm_set1_epi32(mc);
  const __m128i lo = _mm_set1_epi32(-fov - 1), hi = _mm_set1_epi32(fov + 1);
  const __m128i vr0 = _mm_set1_epi32(r0), vc0 = _mm_set1_epi32(c0);
  for (; e + 4 <= count; e += 4, o += 12) {
    const __m128i r =
        _mm_loadu_si128(reinterpret_cast<const __m128i*>(row + e));
    const __m128i c =
        _mm_loadu_si128(reinterpret_cast<const __m128i*>(col + e));
    const __m128i l =
        _mm_loadu_si128(reinterpret_cast<const __m128i*>(level + e));
    const __m128i dr = _mm_sub_epi32(r, vmr), dc = _mm_sub_epi32(c, vmc);
    const __m128i vis = _mm_and_si128(
        _mm_and_si128(_mm_cmpgt_epi32(dr, lo), _mm_cmplt_epi32(dr, hi)),
        _mm_and_si128(_mm_cmpgt_epi32(dc, lo), _mm_cmplt_epi32(dc, hi)));
    const __m128i invisible = _mm_cmpeq_epi32(vis, _mm_setzero_si128());
    // x | ~vis: x where visible, all ones (-1) elsewhere.
    const __m128 vr =
        _mm_cvtepi32_ps(_mm_or_si128(_mm_sub_epi32(r, vr0), invisible));
    const __m128 vc =
        _mm_cvtepi32_ps(_mm_or_si128(_mm_sub_epi32(c, vc0), invisible));
    const __m128 vl = _mm_cvtepi32_ps(_mm_and_si128(l, vis));
    // Interleave to r0 c0 l0 r1 | c1 l1 r2 c2 | l2 r3 c3 l3.
    const __m128 rc_lo = _mm_unpacklo_ps(vr, vc);  // r0 c0 r1 c1
    const __m128 rc_hi = _mm_unpackhi_ps(vr, vc);  // r2 c2 r3 c3
    const __m128 lr_lo = _mm_unpacklo_ps(vl, vr);  // l0 r0 l1 r1
    const __m128 cl_lo = _mm_unpacklo_ps(vc, vl);  // c0 l0 c1 l1
    const __m128 lr_hi = _mm_unpackhi_ps(vl, vr);  // l2 r2 l3 r3
    const __m128 cl_hi = _mm_unpackhi_ps(vc, vl);  // c2 l2 c3 l3
    _mm_storeu_ps(o, _mm_shuffle_ps(rc_lo, lr_lo, _MM_SHUFFLE(3, 0, 1, 0)));
    _mm_storeu_ps(o + 4, _mm_shuffle_ps(cl_lo, rc_hi, _MM_SHUFFLE(1, 0, 3, 2)));
    _mm_storeu_ps(o + 8, _mm_shuffle_ps(lr_hi, cl_hi, _MM_SHUFFLE(3, 2, 3, 0)));
  }
#endif
  for (; e < count; ++e, o += 3) {
    const bool vis =
        (std::abs(row[e] - mr) <= fov) & (std::abs(col[e] - mc) <= fov);
    o[0] = static_cast<float>(vis ? row[e] - r0 : -1);
    o[1] = static_cast<float>(vis ? col[e] - c0 : -1);
    o[2] = static_cast<float>(vis ? level[e] : 0);
  }
}

}  // namespace

void LbfEnv::WriteObservations(absl::Span<float> out) const {
  const int nf = config_.num_food;
  const int offsets[3] = {0, 3 * nf, 3 * nf + 3};
  WritePaddedObservations(out.data(), spec_.obs_dim, offsets);
}

void LbfEnv::WriteGridObservation(int i, float* out) const {
  // Channel-major [agents | foods | access], each S x S row-major; view cell
  // (a, b) is grid cell (row - fov + a, col - fov + b), the agent at the
  // centre (fov, fov). Outside the grid: levels -1, access 0.
  const int g = config_.grid_size, fov = config_.fov, s = ViewSide(config_);
  const int s2 = s * s;
  const LbfAgent& me = agents_[i];
  const int r0 = me.row - fov, c0 = me.col - fov;
  float *agent_ch = out, *food_ch = out + s2, *access = out + 2 * s2;
  for (int a = 0; a < s; ++a) {
    for (int b = 0; b < s; ++b) {
      const int r = r0 + a, c = c0 + b;
      const bool inside = r >= 0 && c >= 0 && r < g && c < g;
      agent_ch[a * s + b] = food_ch[a * s + b] = inside ? 0.f : -1.f;
    }
  }
  auto put = [&](float* ch, int r, int c, int level) {
    const int a = r - r0, b = c - c0;
    if (a >= 0 && b >= 0 && a < s && b < s) ch[a * s + b] = level;
  };
  for (const LbfAgent& o : agents_) put(agent_ch, o.row, o.col, o.level);
  for (const LbfFood& f : foods_) {
    if (!f.eaten) put(food_ch, f.row, f.col, f.level);
  }
  // Access: 1 where both levels are 0 (an empty in-grid cell), and at the
  // centre (staying is always possible).
  for (int k = 0; k < s2; ++k)
    access[k] = (agent_ch[k] + food_ch[k] == 0.f) ? 1.f : 0.f;
  access[fov * s + fov] = 1.f;
}

void LbfEnv::WritePaddedObservations(float* out, size_t row_stride,
                                     const int* block_offsets) const {
  if (config_.grid_observation) {
    for (int i = 0; i < config_.num_agents; ++i)
      WriteGridObservation(i, out + i * row_stride + block_offsets[0]);
    return;
  }
  const int p = config_.num_agents, nf = config_.num_food, fov = config_.fov;
  int32_t* er = ent_row_.data();
  int32_t* ec = ent_col_.data();
  int32_t* el = ent_level_.data();
  for (int f = 0; f < nf; ++f) {
    const LbfFood& food = foods_[f];
    er[f] = food.row + (food.eaten ? kFarRow : 0);
    ec[f] = food.col;
    el[f] = food.level;
  }
  for (int j = 0; j < p; ++j) {
    const LbfAgent& a = agents_[j];
    er[nf + j] = a.row;
    ec[nf + j] = a.col;
    el[nf + j] = a.level;
  }
  const int32_t *ar = er + nf, *ac = ec + nf, *al = el + nf;
  for (int i = 0; i < p; ++i) {
    const int mr = ar[i], mc = ac[i];
    const int r0 = std::max(mr - fov, 0), c0 = std::max(mc - fov, 0);
    float* row = out + i * row_stride;
    WriteEntities(er, ec, el, nf, mr, mc, fov, r0, c0, row + block_offsets[0]);
    float* self = row + block_offsets[1];
    self[0] = static_cast<float>(mr - r0);
    self[1] = static_cast<float>(mc - c0);
    self[2] = static_cast<float>(al[i]);
    // Others in index order, skipping i.
    float* others = row + block_offsets[2];
    WriteEntities(ar, ac, al, i, mr, mc, fov, r0, c0, others);
    WriteEntities(ar + i + 1, ac + i + 1, al + i + 1, p - i - 1, mr, mc, fov,
                  r0, c0, others + 3 * i);
  }
}

void LbfEnv::WriteActionMasks(absl::Span<uint8_t> out) const {
  // Branch-free: the border ring (occ_ = 3) makes every neighbour in range.
  const int w = config_.grid_size + 2;
  const uint8_t* occ = occ_.data();
  uint8_t* m = out.data();
  for (const LbfAgent& a : agents_) {
    const int cur = Idx(a.row, a.col);
    const uint8_t up = occ[cur - w], down = occ[cur + w], left = occ[cur - 1],
                  right = occ[cur + 1];
    m[kNoop] = 1;
    m[kUp] = up == 0;
    m[kDown] = down == 0;
    m[kLeft] = left == 0;
    m[kRight] = right == 0;
    m[kLoad] = (up == 2) | (down == 2) | (left == 2) | (right == 2);
    m += kLbfNumActions;
  }
}

void LbfEnv::ClearOccupancy() {
  const int g = config_.grid_size, w = g + 2;
  std::fill(occ_.begin(), occ_.end(), uint8_t{3});
  for (int r = 0; r < g; ++r) {
    std::fill(occ_.begin() + (r + 1) * w + 1,
              occ_.begin() + (r + 1) * w + 1 + g, uint8_t{0});
  }
}

EpisodeInfo LbfEnv::episode_info() const {
  EpisodeInfo info;
  int eaten = 0;
  for (const LbfFood& f : foods_) eaten += f.eaten;
  info.percent_eaten = foods_.empty() ? 0.0 : 100.0 * eaten / foods_.size();
  return info;
}

json LbfEnv::ToJson() const {
  json agents = json::array(), foods = json::array();
  for (const LbfAgent& a : agents_) {
    agents.push_back({{"row", a.row},
                      {"col", a.col},
                      {"level", a.level},
                      {"loading", a.loading}});
  }
  for (const LbfFood& f : foods_) {
    foods.push_back({{"row", f.row},
                     {"col", f.col},
                     {"level", f.level},
                     {"eaten", f.eaten}});
  }
  json j = {{"family", "lbf"}};
  if (!task_name_.empty()) j["task"] = task_name_;
  j["config"] = LbfConfigToJson(config_);
  j["state"] = {
      {"step_count", step_count_}, {"agents", agents}, {"foods", foods}};
  j["rng"] = rng_.SerializeState();
  return j;
}

namespace {

// Checks entity positions for a config; shared by FromJson and SetState.
absl::Status CheckEntities(const LbfConfig& c,
                           const std::vector<LbfAgent>& agents,
                           const std::vector<LbfFood>& foods, int step_count) {
  const int g = c.grid_size;
  auto in_bounds = [g](int r, int col) {
    return r >= 0 && col >= 0 && r < g && col < g;
  };
  if (static_cast<int>(agents.size()) != c.num_agents) {
    return absl::InvalidArgumentError(
        absl::StrCat("field 'state.agents': expected ", c.num_agents,
                     " agents (config.num_agents), got ", agents.size()));
  }
  if (static_cast<int>(foods.size()) != c.num_food) {
    return absl::InvalidArgumentError(
        absl::StrCat("field 'state.foods': expected ", c.num_food,
                     " foods (config.num_food), got ", foods.size()));
  }
  if (step_count < 0 || step_count > c.time_limit) {
    return absl::InvalidArgumentError(
        absl::StrCat("field 'state.step_count': expected integer in [0, ",
                     c.time_limit, "], got ", step_count));
  }
  for (size_t i = 0; i < agents.size(); ++i) {
    const LbfAgent& a = agents[i];
    if (!in_bounds(a.row, a.col) || a.level < 1) {
      return absl::InvalidArgumentError(
          absl::StrCat("field 'state.agents[", i, "]': position (", a.row, ", ",
                       a.col, ") must lie in the ", g, "x", g,
                       " grid and level (", a.level, ") be >= 1"));
    }
    for (size_t j = 0; j < i; ++j) {
      if (agents[j].row == a.row && agents[j].col == a.col) {
        return absl::InvalidArgumentError(
            absl::StrCat("field 'state.agents[", i, "]': cell (", a.row, ", ",
                         a.col, ") is already taken by agent ", j));
      }
    }
  }
  for (size_t f = 0; f < foods.size(); ++f) {
    const LbfFood& food = foods[f];
    if (!in_bounds(food.row, food.col) || food.level < 1) {
      return absl::InvalidArgumentError(
          absl::StrCat("field 'state.foods[", f, "]': position (", food.row,
                       ", ", food.col, ") must lie in the ", g, "x", g,
                       " grid and level (", food.level, ") be >= 1"));
    }
    if (food.eaten) continue;
    for (size_t j = 0; j < f; ++j) {
      if (!foods[j].eaten && foods[j].row == food.row &&
          foods[j].col == food.col) {
        return absl::InvalidArgumentError(
            absl::StrCat("field 'state.foods[", f, "]': cell (", food.row, ", ",
                         food.col, ") already holds uneaten food ", j));
      }
    }
    for (size_t i = 0; i < agents.size(); ++i) {
      if (agents[i].row == food.row && agents[i].col == food.col) {
        return absl::InvalidArgumentError(
            absl::StrCat("field 'state.foods[", f, "]': cell (", food.row, ", ",
                         food.col, ") is occupied by agent ", i,
                         " (only eaten food may share a cell)"));
      }
    }
  }
  return absl::OkStatus();
}

}  // namespace

absl::Status LbfEnv::FromJson(const json& scenario) {
  namespace ju = json_util;
  const json *config_json = nullptr, *state = nullptr;
  RETURN_IF_ERROR(ju::ReadEnvelope(scenario, "lbf", &config_json, &state));
  RETURN_IF_ERROR(
      ju::CheckKeys(*state, "state", {"step_count", "agents", "foods"}));
  const json *agents_json = nullptr, *foods_json = nullptr;
  RETURN_IF_ERROR(ju::GetArray(*state, "state", "agents", -1, &agents_json));
  RETURN_IF_ERROR(ju::GetArray(*state, "state", "foods", -1, &foods_json));
  // num_agents / num_food default to the state's array lengths.
  json cj = *config_json;
  if (!cj.contains("num_agents") && !agents_json->empty())
    cj["num_agents"] = agents_json->size();
  if (!cj.contains("num_food") && !foods_json->empty())
    cj["num_food"] = foods_json->size();
  ASSIGN_OR_RETURN(LbfConfig config, LbfConfigFromJson(cj, "config"));
  const int g = config.grid_size;
  if (static_cast<int>(agents_json->size()) != config.num_agents) {
    return absl::InvalidArgumentError(absl::StrCat(
        "field 'state.agents': expected array of ", config.num_agents,
        " elements (config.num_agents), got array of ", agents_json->size(),
        " elements"));
  }
  if (static_cast<int>(foods_json->size()) != config.num_food) {
    return absl::InvalidArgumentError(
        absl::StrCat("field 'state.foods': expected array of ", config.num_food,
                     " elements (config.num_food), got array of ",
                     foods_json->size(), " elements"));
  }
  std::vector<LbfAgent> agents(config.num_agents);
  for (int i = 0; i < config.num_agents; ++i) {
    const std::string where = ju::IndexPath("state.agents", i);
    const json& a = (*agents_json)[i];
    RETURN_IF_ERROR(
        ju::CheckKeys(a, where, {"row", "col", "level", "loading"}));
    RETURN_IF_ERROR(ju::GetInt(a, where, "row", 0, g - 1, &agents[i].row));
    RETURN_IF_ERROR(ju::GetInt(a, where, "col", 0, g - 1, &agents[i].col));
    RETURN_IF_ERROR(
        ju::GetInt(a, where, "level", 1, kMaxLevel, &agents[i].level));
    RETURN_IF_ERROR(ju::OptBool(a, where, "loading", &agents[i].loading));
  }
  std::vector<LbfFood> foods(config.num_food);
  for (int f = 0; f < config.num_food; ++f) {
    const std::string where = ju::IndexPath("state.foods", f);
    const json& o = (*foods_json)[f];
    RETURN_IF_ERROR(ju::CheckKeys(o, where, {"row", "col", "level", "eaten"}));
    RETURN_IF_ERROR(ju::GetInt(o, where, "row", 0, g - 1, &foods[f].row));
    RETURN_IF_ERROR(ju::GetInt(o, where, "col", 0, g - 1, &foods[f].col));
    RETURN_IF_ERROR(
        ju::GetInt(o, where, "level", 1, kMaxLevel, &foods[f].level));
    RETURN_IF_ERROR(ju::OptBool(o, where, "eaten", &foods[f].eaten));
  }
  int step_count = 0;
  RETURN_IF_ERROR(ju::OptInt(*state, "state", "step_count", 0,
                             config.time_limit, &step_count));
  RETURN_IF_ERROR(CheckEntities(config, agents, foods, step_count));
  Rng rng = rng_;
  if (auto it = scenario.find("rng"); it != scenario.end() && !it->is_null()) {
    if (!it->is_string()) {
      return absl::InvalidArgumentError(absl::StrCat(
          "field 'rng': expected string, got ", ju::Describe(*it)));
    }
    if (absl::Status s = rng.RestoreState(it->get<std::string>()); !s.ok()) {
      return absl::InvalidArgumentError(
          absl::StrCat("field 'rng': ", s.message()));
    }
  }
  std::string task;
  RETURN_IF_ERROR(ju::OptString(scenario, "", "task", &task));
  // Commit.
  config_ = config;
  Resize();
  agents_ = std::move(agents);
  foods_ = std::move(foods);
  step_count_ = step_count;
  rng_ = rng;
  task_name_ = task;
  RebuildCaches();
  return absl::OkStatus();
}

absl::Status LbfEnv::SetState(const std::vector<LbfAgent>& agents,
                              const std::vector<LbfFood>& foods,
                              int step_count) {
  RETURN_IF_ERROR(CheckEntities(config_, agents, foods, step_count));
  agents_ = agents;
  foods_ = foods;
  step_count_ = step_count;
  RebuildCaches();
  return absl::OkStatus();
}

std::string LbfEnv::Render() const {
  // Cells: '.' empty, agent i as 'A'+i ('a'+i while loading), uneaten food
  // as its level (1-9, '*' above). A legend follows.
  const int g = config_.grid_size;
  std::string grid(static_cast<size_t>(g) * (2 * g + 1), ' ');
  auto put = [&](int r, int c, char ch) {
    grid[r * (2 * g + 1) + 2 * c + 1] = ch;
  };
  for (int r = 0; r < g; ++r) {
    for (int c = 0; c < g; ++c) put(r, c, '.');
    grid[r * (2 * g + 1) + 2 * g] = '\n';
  }
  for (const LbfFood& f : foods_) {
    if (!f.eaten)
      put(f.row, f.col, f.level <= 9 ? static_cast<char>('0' + f.level) : '*');
  }
  for (size_t i = 0; i < agents_.size(); ++i) {
    const char base = agents_[i].loading ? 'a' : 'A';
    put(agents_[i].row, agents_[i].col,
        i < 26 ? static_cast<char>(base + i) : '@');
  }
  int eaten = 0;
  for (const LbfFood& f : foods_) eaten += f.eaten;
  std::string out = absl::StrFormat("LBF %dx%d step %d/%d, eaten %d/%d%s\n", g,
                                    g, step_count_, config_.time_limit, eaten,
                                    static_cast<int>(foods_.size()),
                                    terminated_  ? " (terminated)"
                                    : truncated_ ? " (truncated)"
                                                 : "");
  out += grid;
  for (size_t i = 0; i < agents_.size(); ++i) {
    const LbfAgent& a = agents_[i];
    absl::StrAppendFormat(&out, "agent %d %c at (%d,%d) level %d%s\n",
                          static_cast<int>(i),
                          i < 26 ? static_cast<char>('A' + i) : '@', a.row,
                          a.col, a.level, a.loading ? " loading" : "");
  }
  for (size_t f = 0; f < foods_.size(); ++f) {
    const LbfFood& o = foods_[f];
    absl::StrAppendFormat(&out, "food %d at (%d,%d) level %d%s\n",
                          static_cast<int>(f), o.row, o.col, o.level,
                          o.eaten ? " eaten" : "");
  }
  return out;
}

bool LbfEnv::DrawFrame(Canvas* canvas) const {
  const int g = config_.grid_size, cell = 20;
  canvas->Resize(g * cell + 1, g * cell + 1, {255, 255, 255});
  for (int r = 0; r < g; ++r) {
    for (int c = 0; c < g; ++c)
      canvas->FillCell(r, c, cell, {235, 235, 235}, 1);
  }
  for (const LbfFood& f : foods_) {
    if (f.eaten) continue;
    const int shade = std::max(60, 200 - 40 * f.level);
    canvas->FillCell(f.row, f.col, cell,
                     {40, static_cast<uint8_t>(shade + 40), 40}, 2);
    // Level pips.
    for (int k = 0; k < std::min(f.level, 9); ++k) {
      canvas->FillRect(f.col * cell + 4 + (k % 3) * 4,
                       f.row * cell + 4 + (k / 3) * 4, 2, 2, {255, 255, 255});
    }
  }
  static const Rgb kColors[] = {{220, 50, 47},  {38, 139, 210},  {211, 54, 130},
                                {181, 137, 0},  {108, 113, 196}, {203, 75, 22},
                                {42, 161, 152}, {90, 90, 90}};
  for (size_t i = 0; i < agents_.size(); ++i) {
    const LbfAgent& a = agents_[i];
    if (a.loading) canvas->FillCell(a.row, a.col, cell, {0, 0, 0}, 1);
    canvas->FillCell(a.row, a.col, cell, kColors[i % 8], 3);
    for (int k = 0; k < std::min(a.level, 9); ++k) {
      canvas->FillRect(a.col * cell + 5 + (k % 3) * 4,
                       a.row * cell + 5 + (k / 3) * 4, 2, 2, {255, 255, 255});
    }
  }
  return true;
}

}  // namespace mtmarl::envs::lbf
