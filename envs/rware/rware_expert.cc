// File: envs/rware/rware_expert.cc
#include "envs/rware/rware_expert.h"

#include <algorithm>
#include <climits>
#include <cstdint>
#include <cstdlib>
#include <functional>
#include <utility>
#include <vector>

#include "common/logging.h"
#include "envs/rware/rware_env.h"

namespace mtmarl::envs {
namespace {

constexpr uint8_t kFree = 255;
constexpr int kNever = INT_MAX;
constexpr int kInf = INT_MAX / 4;

// One planned step: the action taken at time t and the state at t + 1.
struct PlanStep {
  int32_t action;
  int32_t cell;
  int8_t dir;
  int8_t carry;
};

enum class Finish {
  kArrive,      // reach a target cell (a goal) and go on
  kToggleStay,  // reach the target, TOGGLE_LOAD in place (pick up) and go on
  kTogglePark,  // reach the target, TOGGLE_LOAD (drop), then stay forever
  kPark,        // reach the target and stay forever
};

enum class SearchResult { kFail, kReached, kTimeUp };

struct Leg {
  int start_cell = 0;
  int start_dir = 0;
  int t0 = 0;
  int tmax = 0;  // no node beyond this time is expanded
  bool loaded = false;
  Finish finish = Finish::kArrive;
  const uint8_t* target = nullptr;  // per cell
  // Per (cell, dir) lower bound (index cell * 4 + dir): the exact move + turn
  // cost to the nearest target ignoring other agents, or nullptr: Manhattan
  // distance to (tx, ty) plus the turns it needs (exact for an unloaded
  // agent, which may pass anywhere).
  const int32_t* h = nullptr;
  int tx = 0, ty = 0;
  // Delivery leg: also bound the arrival by the first time each goal cell is
  // free (goal_h_ / goal_free_), so queueing for a busy goal does not make A*
  // expand every node of the waiting plateau.
  bool goal_times = false;
};

struct AgentPlan {
  int t0 = 0;
  std::vector<PlanStep>
      steps;  // steps[k]: action at t0 + k, state at t0 + k + 1
  int start_cell = 0;
  int8_t start_dir = 0;
  int8_t start_carry = 0;
  int claim = -1;  // claimed (requested) shelf to pick up
  int drop = -1;   // claimed drop cell
  int retry_at = 0;
  int fails = 0;
  int8_t wiggle = 0;
  int end() const { return t0 + static_cast<int>(steps.size()); }
  int final_cell() const {
    return steps.empty() ? start_cell : steps.back().cell;
  }
  int final_carry() const {
    return steps.empty() ? start_carry : steps.back().carry;
  }
};

class RwareExpert final : public Policy {
 public:
  explicit RwareExpert(const RwareExpertConfig& config) : cfg_(config) {}

  void Reset(const Env& env) override { need_reset_ = true; }

  void Act(const Env& env, Rng& rng, absl::Span<int32_t> actions) override {
    const auto* e = dynamic_cast<const RwareEnv*>(&env);
    MT_CHECK(e != nullptr) << "the RWARE expert needs an RwareEnv";
    env_ = e;
    const int now = e->step_count();
    if (e->terminated() || e->truncated()) {
      for (int i = 0; i < e->num_agents(); ++i) actions[i] = kRwareNoop;
      need_reset_ = true;
      return;
    }
    if (need_reset_ || now != last_now_ + 1 || e->rows() != rows_ ||
        e->cols() != cols_ || e->num_agents() != n_ ||
        e->config().time_limit != T_) {
      FullReset(now);
    } else {
      DetectDeviations(now);
    }
    need_reset_ = false;
    last_now_ = now;
    // Guard: a planned FORWARD that the mask now forbids would become a NOOP
    // (and maybe drop the shelf): re-plan that agent instead.
    for (int i = 0; i < n_; ++i) {
      const AgentPlan& p = plans_[i];
      if (now >= p.t0 && now < p.end() &&
          p.steps[now - p.t0].action == kRwareForward &&
          !e->Legal(i, kRwareForward)) {
        Invalidate(i, now);
      }
    }
    AssignTasks(now);
    PlanAgents(now);
    for (int i = 0; i < n_; ++i) {
      AgentPlan& p = plans_[i];
      if (now >= p.t0 && now < p.end()) {
        actions[i] = p.steps[now - p.t0].action;
      } else {
        const RwareAgent& a = e->agent(i);
        if (a.carrying && !e->IsHighway(a.x, a.y)) {
          p.wiggle ^= 1;  // wait without dropping the shelf
          actions[i] = p.wiggle ? kRwareLeft : kRwareRight;
        } else {
          actions[i] = kRwareNoop;
        }
      }
    }
  }

 private:
  int Cell(int x, int y) const { return x * cols_ + y; }
  int CellOf(const RwareAgent& a) const { return Cell(a.x, a.y); }

  // Another agent than `self` holds `cell` at time t (a reservation or a park).
  bool Occ(int cell, int t, int self) const {
    if (t <= T_ + 1) {
      const uint8_t r = res_[static_cast<size_t>(t) * cells_ + cell];
      if (r != kFree && r != self) return true;
    }
    return park_from_[cell] <= t && park_agent_[cell] != self;
  }
  bool ParkFree(int cell, int t, int self) const {
    if (park_agent_[cell] >= 0 && park_agent_[cell] != self) return false;
    for (int tau = t; tau <= T_ + 1; ++tau) {
      const uint8_t r = res_[static_cast<size_t>(tau) * cells_ + cell];
      if (r != kFree && r != self) return false;
    }
    return true;
  }
  bool Valid(int cell, int t, bool entering, int self) const {
    return !Occ(cell, t, self) && !Occ(cell, t + 1, self) &&
           !(entering && Occ(cell, t - 1, self));
  }

  void Reserve(int i) {
    const AgentPlan& p = plans_[i];
    int cell = p.start_cell;
    for (int k = 0; k <= static_cast<int>(p.steps.size()); ++k) {
      if (k > 0) cell = p.steps[k - 1].cell;
      const int t = p.t0 + k;
      if (t <= T_ + 1)
        res_[static_cast<size_t>(t) * cells_ + cell] = static_cast<uint8_t>(i);
    }
    park_from_[cell] = p.end();
    park_agent_[cell] = static_cast<int16_t>(i);
    if (p.drop >= 0) drop_claim_[p.drop] = static_cast<int16_t>(i);
  }
  void Clear(int i) {
    AgentPlan& p = plans_[i];
    int cell = p.start_cell;
    for (int k = 0; k <= static_cast<int>(p.steps.size()); ++k) {
      if (k > 0) cell = p.steps[k - 1].cell;
      const int t = p.t0 + k;
      if (t <= T_ + 1) {
        uint8_t& r = res_[static_cast<size_t>(t) * cells_ + cell];
        if (r == i) r = kFree;
      }
    }
    if (park_agent_[cell] == i) {
      park_agent_[cell] = -1;
      park_from_[cell] = kNever;
    }
    if (p.drop >= 0 && drop_claim_[p.drop] == i) drop_claim_[p.drop] = -1;
    p.drop = -1;
  }
  // Plan = stay at the current cell from `now` on.
  void SetParked(int i, int now) {
    AgentPlan& p = plans_[i];
    const RwareAgent& a = env_->agent(i);
    p.t0 = now;
    p.steps.clear();
    p.start_cell = CellOf(a);
    p.start_dir = a.dir;
    p.start_carry = a.carrying;
    p.drop = -1;
  }

  void FullReset(int now) {
    const RwareEnv& e = *env_;
    rows_ = e.rows();
    cols_ = e.cols();
    cells_ = rows_ * cols_;
    n_ = e.num_agents();
    T_ = e.config().time_limit;
    MT_CHECK(n_ < kFree) << "the RWARE expert supports at most 254 agents";
    res_.assign(static_cast<size_t>(T_ + 2) * cells_, kFree);
    park_from_.assign(cells_, kNever);
    park_agent_.assign(cells_, -1);
    drop_claim_.assign(cells_, -1);
    shelf_claim_.assign(e.num_shelves(), -1);
    highway_.assign(cells_, 0);
    for (int x = 0; x < rows_; ++x) {
      for (int y = 0; y < cols_; ++y) highway_[Cell(x, y)] = e.IsHighway(x, y);
    }
    goal_target_.assign(cells_, 0);
    target_.assign(cells_, 0);
    for (const auto& g : e.goals()) goal_target_[Cell(g[0], g[1])] = 1;
    goal_dist_.assign(static_cast<size_t>(cells_) * 4, kInf);
    DirBfs(goal_target_, /*loaded=*/true, &goal_dist_);
    for (int k = 0; k < 2; ++k) {
      std::fill(target_.begin(), target_.end(), 0);
      const auto& g = e.goals()[k];
      goal_cell_[k] = Cell(g[0], g[1]);
      target_[goal_cell_[k]] = 1;
      goal_h_[k].assign(static_cast<size_t>(cells_) * 4, kInf);
      DirBfs(target_, /*loaded=*/true, &goal_h_[k]);
      goal_free_[k].assign(T_ + 3, kInf);
    }
    dist_.assign(static_cast<size_t>(cells_) * 4, kInf);
    horizon_ = cfg_.horizon > 0 ? cfg_.horizon : 6 * (rows_ + cols_) + 60;
    plans_.assign(n_, AgentPlan{});
    for (int i = 0; i < n_; ++i) {
      plans_[i].steps.reserve(4 * horizon_);
      SetParked(i, now);
      plans_[i].retry_at = now;
      Reserve(i);
    }
    buf_.reserve(4 * horizon_);
  }

  // Reverse BFS over (cell, dir) states from the target cells: (*dist)[c * 4
  // + d] is the least number of moves and turns from (c, d) to a target on an
  // empty map, under Search's rules (a loaded agent stands only on highway
  // cells and enters only highway or target cells). kInf where unreachable.
  // This is A*'s heuristic: admissible and consistent, and, unlike a per-cell
  // distance, it counts turns, so far fewer equal-f nodes get expanded.
  void DirBfs(const std::vector<uint8_t>& target, bool loaded,
              std::vector<int32_t>* dist) {
    std::fill(dist->begin(), dist->end(), kInf);
    queue_.clear();
    for (int c = 0; c < cells_; ++c) {
      if (!target[c]) continue;
      for (int d = 0; d < 4; ++d) {
        (*dist)[c * 4 + d] = 0;
        queue_.push_back(c * 4 + d);
      }
    }
    for (size_t q = 0; q < queue_.size(); ++q) {
      const int s = queue_[q];
      const int c = s >> 2, d = s & 3;
      const int k = (*dist)[s] + 1;
      // Turn predecessors: (c, d +- 1) turned into d.
      if (!loaded || highway_[c]) {
        for (int pd : {(d + 1) & 3, (d + 3) & 3}) {
          int32_t& v = (*dist)[c * 4 + pd];
          if (v == kInf) {
            v = k;
            queue_.push_back(c * 4 + pd);
          }
        }
      }
      // Forward predecessor: the cell behind c along d.
      const int px = c / cols_ - kRwareDx[d], py = c % cols_ - kRwareDy[d];
      if (px < 0 || px >= rows_ || py < 0 || py >= cols_) continue;
      const int pc = Cell(px, py);
      if (loaded && !highway_[pc]) continue;
      int32_t& v = (*dist)[pc * 4 + d];
      if (v == kInf) {
        v = k;
        queue_.push_back(pc * 4 + d);
      }
    }
  }
  static int TurnsBetween(int a, int b) {
    const int d = (a - b) & 3;
    return d == 3 ? 1 : d;
  }
  // Least turns for a walk from facing `dir` with displacement (dx, dy).
  static int MinTurns(int dir, int dx, int dy) {
    int need[2], n = 0;
    if (dx != 0) need[n++] = dx < 0 ? kRwareUp : 2;
    if (dy != 0) need[n++] = dy > 0 ? 1 : 3;
    if (n == 0) return 0;
    if (n == 1) return TurnsBetween(dir, need[0]);
    return (dir == need[0] || dir == need[1]) ? 1 : 2;
  }

  // Compares every agent with its plan; re-plans deviating agents.
  void DetectDeviations(int now) {
    for (int i = 0; i < n_; ++i) {
      const AgentPlan& p = plans_[i];
      const RwareAgent& a = env_->agent(i);
      bool ok;
      if (now >= p.end()) {
        ok = CellOf(a) == p.final_cell() && a.carrying == p.final_carry();
      } else if (now <= p.t0) {
        ok = now == p.t0 && CellOf(a) == p.start_cell && a.dir == p.start_dir &&
             a.carrying == p.start_carry;
      } else {
        const PlanStep& s = p.steps[now - p.t0 - 1];
        ok = CellOf(a) == s.cell && a.dir == s.dir && a.carrying == s.carry;
      }
      if (!ok) Invalidate(i, now);
    }
  }

  // Agent i stays where it is from now on; every agent whose reservation
  // conflicts with that is invalidated too (cascade).
  void Invalidate(int i, int now) {
    Clear(i);
    SetParked(i, now);
    const int c = plans_[i].start_cell;
    for (int tau = now; tau <= T_ + 1; ++tau) {
      const uint8_t r = res_[static_cast<size_t>(tau) * cells_ + c];
      if (r != kFree && r != i && !IsParkedNow(r, now)) Invalidate(r, now);
    }
    if (park_agent_[c] >= 0 && park_agent_[c] != i &&
        !IsParkedNow(park_agent_[c], now)) {
      Invalidate(park_agent_[c], now);
    }
    Reserve(i);
    plans_[i].retry_at = now;
  }
  bool IsParkedNow(int j, int now) const {
    const AgentPlan& p = plans_[j];
    return p.t0 == now && p.steps.empty() &&
           p.start_cell == CellOf(env_->agent(j));
  }

  bool Carried(int shelf) const {
    const RwareShelf& s = env_->shelf(shelf);
    const int a = env_->AgentAt(s.x, s.y);
    return a >= 0 && env_->agent(a).carrying;
  }
  bool ClaimValid(int i) const {
    const int s = plans_[i].claim;
    return s >= 0 && env_->InQueue(s) && !Carried(s) &&
           !env_->agent(i).carrying;
  }

  // Greedy matching of unclaimed requested shelves to idle agents by distance.
  void AssignTasks(int now) {
    const RwareEnv& e = *env_;
    for (int i = 0; i < n_; ++i) {
      AgentPlan& p = plans_[i];
      if (p.claim >= 0 && !ClaimValid(i)) {
        if (shelf_claim_[p.claim] == i) shelf_claim_[p.claim] = -1;
        p.claim = -1;
      }
    }
    idle_.clear();
    for (int i = 0; i < n_; ++i) {
      const AgentPlan& p = plans_[i];
      if (p.claim < 0 && !e.agent(i).carrying && now >= p.end())
        idle_.push_back(i);
    }
    free_.clear();
    for (int s : e.request_queue()) {
      if (shelf_claim_[s] < 0 && !Carried(s)) free_.push_back(s);
    }
    while (!idle_.empty() && !free_.empty()) {
      int best = kInf, bi = 0, bs = 0;
      for (size_t a = 0; a < idle_.size(); ++a) {
        const RwareAgent& ag = e.agent(idle_[a]);
        for (size_t s = 0; s < free_.size(); ++s) {
          const RwareShelf& sh = e.shelf(free_[s]);
          const int d = std::abs(ag.x - sh.x) + std::abs(ag.y - sh.y);
          if (d < best) {
            best = d;
            bi = static_cast<int>(a);
            bs = static_cast<int>(s);
          }
        }
      }
      const int agent = idle_[bi], shelf = free_[bs];
      plans_[agent].claim = shelf;
      plans_[agent].retry_at = std::min(plans_[agent].retry_at, now);
      shelf_claim_[shelf] = static_cast<int16_t>(agent);
      idle_.erase(idle_.begin() + bi);
      free_.erase(free_.begin() + bs);
    }
  }

  void PlanAgents(int now) {
    order_.clear();
    for (int pass = 0; pass < 2; ++pass) {
      for (int i = 0; i < n_; ++i) {
        const AgentPlan& p = plans_[i];
        if (now < p.end() || p.retry_at > now) continue;
        const bool loaded = env_->agent(i).carrying != 0;
        if ((pass == 0) == loaded) order_.push_back(i);
      }
    }
    for (int i : order_) {
      AgentPlan& p = plans_[i];
      const RwareAgent& a = env_->agent(i);
      // An idle agent must not park on a highway (it would block loaded
      // traffic) nor on an empty slot (a loaded agent may need it for a drop).
      const bool needs = a.carrying || p.claim >= 0 || highway_[CellOf(a)] ||
                         env_->ShelfAt(a.x, a.y) < 0;
      if (!needs) continue;
      if (TryPlan(i, now)) {
        p.fails = 0;
        p.retry_at = now;
      } else {
        ++p.fails;
        if (p.fails >= 3 && p.claim >= 0 && !a.carrying) {
          // Give the shelf back so that another agent (e.g. one parked under
          // it) can take it.
          if (shelf_claim_[p.claim] == i) shelf_claim_[p.claim] = -1;
          p.claim = -1;
        }
        const int backoff =
            std::min(cfg_.max_backoff, 1 << std::min(p.fails - 1, 10));
        p.retry_at = now + backoff;
      }
    }
  }

  // Plans agent i's remaining cycle from its current state. On failure the
  // agent stays parked where it is.
  bool TryPlan(int i, int now) {
    const RwareEnv& e = *env_;
    const RwareAgent& a = e.agent(i);
    AgentPlan& p = plans_[i];
    Clear(i);
    SetParked(i, now);
    const int tmax = std::min(T_, now + horizon_);
    buf_.clear();
    int cell = CellOf(a), dir = a.dir, t = now;
    int drop = -1;
    int pick_cell = -1;  // the slot this plan empties by picking its shelf up
    bool done = false;   // the episode's time limit was reached by the plan
    auto run = [&](Leg& leg) -> bool {
      leg.start_cell = cell;
      leg.start_dir = dir;
      leg.t0 = t;
      leg.tmax = tmax;
      const SearchResult r = Search(leg, i, &cell, &dir, &t);
      if (r == SearchResult::kFail) return false;
      if (r == SearchResult::kTimeUp) done = true;
      return true;
    };
    bool ok = true;
    const bool carrying = a.carrying != 0;
    int phase;  // 0: pick up, 1: deliver, 2: drop, 3: evade
    if (carrying) {
      const int s = e.ShelfAt(a.x, a.y);
      phase = (s >= 0 && e.InQueue(s) && p.fails < 4) ? 1 : 2;
    } else if (ClaimValid(i)) {
      phase = 0;
    } else {
      phase = 3;
    }
    if (phase == 0) {
      const RwareShelf& sh = e.shelf(p.claim);
      std::fill(target_.begin(), target_.end(), 0);
      target_[Cell(sh.x, sh.y)] = 1;
      Leg leg;
      leg.loaded = false;
      leg.finish = Finish::kToggleStay;
      leg.target = target_.data();
      leg.tx = sh.x;
      leg.ty = sh.y;
      ok = run(leg);
      if (ok && !done) {
        pick_cell = cell;
        buf_.push_back({kRwareToggleLoad, cell, static_cast<int8_t>(dir), 1});
        ++t;
        done = t >= T_;
      }
      phase = 1;
    }
    if (ok && !done && phase == 1) {
      Leg leg;
      leg.loaded = true;
      leg.finish = Finish::kArrive;
      leg.target = goal_target_.data();
      leg.h = goal_dist_.data();
      leg.goal_times = true;
      ok = run(leg);
      phase = 2;
    }
    if (ok && !done && phase == 2) {
      // Drop candidates: empty, unclaimed shelf slots nobody parks on.
      // Its own cell counts when it stands on a slot with the shelf it carries.
      const int own = carrying ? CellOf(a) : -1;
      int candidates = 0;
      for (int c = 0; c < cells_; ++c) {
        target_[c] = !highway_[c] &&
                     (e.ShelfAt(c / cols_, c % cols_) < 0 || c == pick_cell ||
                      c == own) &&
                     (drop_claim_[c] < 0 || drop_claim_[c] == i) &&
                     (park_agent_[c] < 0 || park_agent_[c] == i);
        candidates += target_[c];
      }
      DirBfs(target_, /*loaded=*/true, &dist_);
      Leg leg;
      leg.loaded = true;
      leg.finish = Finish::kTogglePark;
      leg.target = target_.data();
      leg.h = dist_.data();
      ok = candidates > 0 && run(leg);
      if (ok && !done) {
        buf_.push_back({kRwareToggleLoad, cell, static_cast<int8_t>(dir), 0});
        ++t;
        drop = cell;
      }
    } else if (phase == 3) {
      // Idle on a highway or an empty slot: park under an unrequested shelf
      // instead, out of the loaded agents' way.
      int candidates = 0;
      for (int c = 0; c < cells_; ++c) {
        const int sid = e.ShelfAt(c / cols_, c % cols_);
        target_[c] = !highway_[c] && sid >= 0 && !e.InQueue(sid) &&
                     drop_claim_[c] < 0 &&
                     (park_agent_[c] < 0 || park_agent_[c] == i);
        candidates += target_[c];
      }
      for (int j = 0; j < n_; ++j) {
        if (plans_[j].claim >= 0) {
          const RwareShelf& sh = e.shelf(plans_[j].claim);
          target_[Cell(sh.x, sh.y)] = 0;
        }
      }
      DirBfs(target_, /*loaded=*/false, &dist_);
      Leg leg;
      leg.loaded = false;
      leg.finish = Finish::kPark;
      leg.target = target_.data();
      leg.h = dist_.data();
      ok = candidates > 0 && run(leg);
    }
    if (!ok) {
      Reserve(i);  // parked at the current cell
      return false;
    }
    p.steps.swap(buf_);
    p.drop = drop;
    Reserve(i);
    return true;
  }

  // Space-time A* for one leg of agent `self`. Appends the steps to buf_ and
  // returns the end state.
  SearchResult Search(const Leg& leg, int self, int* end_cell, int* end_dir,
                      int* end_t) {
    const int wg = std::max(1, cfg_.cost_weight);
    const int wh = std::max(0, cfg_.heuristic_weight);
    ++stamp_;
    if (hash_keys_.empty()) {
      size_t cap = 1;
      while (cap < static_cast<size_t>(cfg_.max_expansions) * 8) cap <<= 1;
      hash_keys_.assign(cap, 0);
      hash_stamp_.assign(cap, 0);
      nodes_.reserve(static_cast<size_t>(cfg_.max_expansions) * 4 + 16);
      heap_.reserve(static_cast<size_t>(cfg_.max_expansions) * 4 + 16);
    }
    nodes_.clear();
    // Open list: a binary min-heap of packed keys (f, then the later time,
    // then the earlier node), one integer compare per heap step.
    heap_.clear();
    if (leg.goal_times) {
      // goal_free_[k][tau - t0]: the first time >= tau at which goal k is not
      // held by another agent (kInf if never before T + 2).
      const int span = T_ + 2 - leg.t0;
      for (int k = 0; k < 2; ++k) {
        int next = kInf;
        for (int d = span; d >= 0; --d) {
          if (!Occ(goal_cell_[k], leg.t0 + d, self)) next = leg.t0 + d;
          goal_free_[k][d] = next;
        }
      }
    }
    auto heuristic = [&](int cell, int dir, int t) -> int {
      if (t >= T_) return 0;
      if (leg.goal_times) {
        // Arrival at goal k needs d_k(cell, dir) steps and goal k free then;
        // reaching the time limit also ends the search. Consistent: f never
        // decreases along an edge.
        int best = kInf;
        bool reachable = false;
        for (int k = 0; k < 2; ++k) {
          const int d = goal_h_[k][cell * 4 + dir];
          if (d >= kInf) continue;
          reachable = true;
          const int a = t + d;
          if (a >= T_) {
            best = std::min(best, T_ - t);
            continue;
          }
          const int free_at = goal_free_[k][a - leg.t0];
          best = std::min(best, free_at >= kInf ? T_ - t : free_at - t);
        }
        return reachable ? std::min(best, T_ - t) : 0;
      }
      if (leg.h != nullptr) {
        const int v = leg.h[cell * 4 + dir];
        return v >= kInf ? 0 : v;
      }
      const int dx = leg.tx - cell / cols_, dy = leg.ty - cell % cols_;
      return std::abs(dx) + std::abs(dy) + MinTurns(dir, dx, dy);
    };
    auto push = [&](int cell, int dir, int t, int parent, int action) {
      const uint64_t key =
          (static_cast<uint64_t>(t - leg.t0) * cells_ + cell) * 4 +
          static_cast<uint64_t>(dir);
      const size_t mask = hash_keys_.size() - 1;
      // Identity hash: nodes explored together are close in (t, cell), so
      // their slots are too (cache friendly); linear probing resolves wraps.
      size_t slot = key & mask;
      while (hash_stamp_[slot] == stamp_) {
        if (hash_keys_[slot] == key) return;
        slot = (slot + 1) & mask;
      }
      hash_stamp_[slot] = stamp_;
      hash_keys_[slot] = key;
      nodes_.push_back({cell, t, parent, static_cast<int8_t>(dir),
                        static_cast<int8_t>(action)});
      const int f = (t - leg.t0) * wg + heuristic(cell, dir, t) * wh;
      const uint64_t later = 1023 - std::min(t - leg.t0, 1023);
      heap_.push_back(static_cast<uint64_t>(f) << 42 | later << 32 |
                      static_cast<uint64_t>(nodes_.size() - 1));
      std::push_heap(heap_.begin(), heap_.end(), std::greater<uint64_t>());
    };
    push(leg.start_cell, leg.start_dir, leg.t0, -1, -1);
    int expansions = 0;
    const int8_t carry = leg.loaded ? 1 : 0;
    while (!heap_.empty()) {
      std::pop_heap(heap_.begin(), heap_.end(), std::greater<uint64_t>());
      const int idx = static_cast<int>(heap_.back() & 0xFFFFFFFFu);
      heap_.pop_back();
      const Node n = nodes_[idx];
      bool goal = false;
      if (leg.target[n.cell]) {
        switch (leg.finish) {
          case Finish::kArrive:
            goal = n.t > leg.t0;  // a delivery needs the shelf on the goal at a
                                  // step's end
            break;
          case Finish::kToggleStay:
            goal = Valid(n.cell, n.t + 1, false, self);
            break;
          case Finish::kTogglePark:
            goal = ParkFree(n.cell, n.t + 1, self);
            break;
          case Finish::kPark:
            goal = ParkFree(n.cell, n.t, self);
            break;
        }
      }
      const bool time_up = n.t >= T_;
      if (goal || time_up) {
        const size_t first = buf_.size();
        for (int k = idx; nodes_[k].parent >= 0; k = nodes_[k].parent) {
          buf_.push_back(
              {nodes_[k].action, nodes_[k].cell, nodes_[k].dir, carry});
        }
        std::reverse(buf_.begin() + first, buf_.end());
        *end_cell = n.cell;
        *end_dir = n.dir;
        *end_t = n.t;
        return goal ? SearchResult::kReached : SearchResult::kTimeUp;
      }
      static const int kMaxE =
          getenv("MAXE") ? atoi(getenv("MAXE")) : cfg_.max_expansions;
      if (++expansions > kMaxE) return SearchResult::kFail;
      if (n.t >= leg.tmax) continue;
      const bool on_highway = highway_[n.cell] != 0;
      if (leg.loaded && !on_highway && n.cell != leg.start_cell)
        continue;  // failed target
      const int t1 = n.t + 1;
      const int x = n.cell / cols_, y = n.cell % cols_;
      const int nx = x + kRwareDx[n.dir], ny = y + kRwareDy[n.dir];
      if (nx >= 0 && nx < rows_ && ny >= 0 && ny < cols_) {
        const int nc = Cell(nx, ny);
        if ((!leg.loaded || highway_[nc] || leg.target[nc]) &&
            Valid(nc, t1, true, self)) {
          push(nc, n.dir, t1, idx, kRwareForward);
        }
      }
      if (Valid(n.cell, t1, false, self)) {
        if (!(leg.loaded && !on_highway))
          push(n.cell, n.dir, t1, idx, kRwareNoop);
        push(n.cell, (n.dir + 3) & 3, t1, idx, kRwareLeft);
        push(n.cell, (n.dir + 1) & 3, t1, idx, kRwareRight);
      }
    }
    return SearchResult::kFail;
  }

  struct Node {
    int32_t cell;
    int32_t t;
    int32_t parent;
    int8_t dir;
    int8_t action;
  };
  RwareExpertConfig cfg_;
  const RwareEnv* env_ = nullptr;
  bool need_reset_ = true;
  int last_now_ = -2;
  int rows_ = 0, cols_ = 0, cells_ = 0, n_ = 0, T_ = 0, horizon_ = 0;
  std::vector<uint8_t> res_;  // [(T + 2) x cells]: agent index or kFree
  std::vector<int32_t> park_from_;
  std::vector<int16_t> park_agent_;
  std::vector<int16_t> drop_claim_;
  std::vector<int16_t> shelf_claim_;
  std::vector<uint8_t> highway_, goal_target_, target_;
  std::vector<int32_t> goal_dist_, dist_, queue_;
  int goal_cell_[2] = {0, 0};
  std::vector<int32_t> goal_h_[2];     // per goal, per (cell, dir): DirBfs
  std::vector<int32_t> goal_free_[2];  // per goal, per time from a leg's t0
  std::vector<AgentPlan> plans_;
  std::vector<PlanStep> buf_;
  std::vector<int> idle_, free_, order_;
  std::vector<Node> nodes_;
  std::vector<uint64_t> heap_;  // open list: f << 42 | (1023 - g) << 32 | node
  std::vector<uint64_t> hash_keys_;
  std::vector<uint32_t> hash_stamp_;
  uint32_t stamp_ = 0;
};

}  // namespace

std::unique_ptr<Policy> MakeRwareExpert(const RwareExpertConfig& config) {
  return std::make_unique<RwareExpert>(config);
}

}  // namespace mtmarl::envs
