#include "envs/lbf/lbf_expert.h"

#include <algorithm>
#include <array>
#include <climits>
#include <cstdlib>
#include <vector>

#include "envs/lbf/lbf.h"

namespace mtmarl::envs::lbf {
namespace {

constexpr int kInf = INT_MAX / 4;

struct Coalition {
  int food = -1;
  std::vector<int> agents;  // agent ids
  std::vector<int> cells;   // reserved cell (flat) per member
};

class LbfExpert : public Policy {
 public:
  void Reset(const Env& env) override {
    commits_.clear();
    last_step_ = 0;
    const auto* lbf = dynamic_cast<const LbfEnv*>(&env);
    if (lbf == nullptr) return;
    const int p = lbf->config().num_agents, g = lbf->config().grid_size;
    commit_of_.assign(p, -1);
    stuck_.assign(p, 0);
    last_pos_.assign(p, -1);
    dist_.assign(static_cast<size_t>(p) * g * g, kInf);
    scratch_.assign(static_cast<size_t>(g) * g, kInf);
    queue_.assign(static_cast<size_t>(g) * g, 0);
  }

  void Act(const Env& env, Rng& rng, absl::Span<int32_t> actions) override {
    const auto* lbf = dynamic_cast<const LbfEnv*>(&env);
    if (lbf == nullptr) {
      std::fill(actions.begin(), actions.end(), 0);
      return;
    }
    const LbfConfig& c = lbf->config();
    const int p = c.num_agents, g = c.grid_size;
    if (static_cast<int>(commit_of_.size()) != p ||
        dist_.size() != static_cast<size_t>(p) * g * g ||
        lbf->step_count() < last_step_) {
      Reset(
          env);  // new episode without Reset() (e.g. auto-reset), or new sizes
    }
    last_step_ = lbf->step_count();
    const auto& agents = lbf->agents();
    const auto& foods = lbf->foods();
    mask_.resize(static_cast<size_t>(p) * kLbfNumActions);
    lbf->WriteActionMasks(absl::MakeSpan(mask_));
    blocked_.assign(static_cast<size_t>(g) * g, 0);
    for (const LbfFood& f : foods) {
      if (!f.eaten) blocked_[f.row * g + f.col] = 1;
    }
    // Drop commitments whose food is gone (or that no longer fit the state).
    for (size_t k = 0; k < commits_.size();) {
      const Coalition& co = commits_[k];
      bool valid =
          co.food < static_cast<int>(foods.size()) && !foods[co.food].eaten;
      for (int cell : co.cells) {
        valid = valid && std::abs(cell / g - foods[co.food].row) +
                                 std::abs(cell % g - foods[co.food].col) ==
                             1;
      }
      if (!valid) {
        commits_.erase(commits_.begin() + k);
      } else {
        ++k;
      }
    }
    std::fill(commit_of_.begin(), commit_of_.end(), -1);
    for (size_t k = 0; k < commits_.size(); ++k) {
      for (int a : commits_[k].agents) commit_of_[a] = static_cast<int>(k);
    }
    // Distances from every agent (around uneaten food).
    for (int i = 0; i < p; ++i)
      Bfs(g, agents[i].row * g + agents[i].col, &dist_[i * g * g]);
    AssignFree(*lbf);
    // Reserved cells.
    reserved_.assign(static_cast<size_t>(g) * g, 0);
    for (const Coalition& co : commits_) {
      for (int cell : co.cells) reserved_[cell] = 1;
    }
    // Progress bookkeeping.
    for (int i = 0; i < p; ++i) {
      const int cur = agents[i].row * g + agents[i].col;
      stuck_[i] = (cur == last_pos_[i]) ? stuck_[i] + 1 : 0;
      last_pos_[i] = cur;
    }
    targeted_.assign(static_cast<size_t>(g) * g, 0);
    for (int i = 0; i < p; ++i) {
      const int cur = agents[i].row * g + agents[i].col;
      const uint8_t* m = &mask_[static_cast<size_t>(i) * kLbfNumActions];
      int32_t act = kNoop;
      const int k = commit_of_[i];
      if (k >= 0) {
        const Coalition& co = commits_[k];
        const size_t slot = std::find(co.agents.begin(), co.agents.end(), i) -
                            co.agents.begin();
        const int goal = co.cells[slot];
        if (cur == goal) {
          bool all_in = true;
          for (size_t s = 0; s < co.agents.size(); ++s) {
            const LbfAgent& a = agents[co.agents[s]];
            all_in = all_in && a.row * g + a.col == co.cells[s];
          }
          act = all_in ? kLoad : kNoop;
          stuck_[i] = 0;
        } else {
          act = StepToward(g, cur, goal, m, rng);
          if (act == kNoop && stuck_[i] >= 2)
            act = SideStep(g, cur, m, rng, /*avoid_reserved=*/false);
        }
      } else if (reserved_[cur]) {
        act = SideStep(g, cur, m, rng, /*avoid_reserved=*/true);
      }
      if (act >= kUp && act <= kRight) {
        targeted_[cur + kLbfActionRowDelta[act] * g + kLbfActionColDelta[act]] =
            1;
      }
      actions[i] = act;
    }
  }

 private:
  void Bfs(int g, int src, int* dist) {
    std::fill(dist, dist + g * g, kInf);
    int head = 0, tail = 0;
    dist[src] = 0;
    queue_[tail++] = src;
    while (head < tail) {
      const int u = queue_[head++];
      const int r = u / g, c = u % g;
      for (int d = 1; d <= 4; ++d) {
        const int nr = r + kLbfActionRowDelta[d],
                  nc = c + kLbfActionColDelta[d];
        if (nr < 0 || nc < 0 || nr >= g || nc >= g) continue;
        const int v = nr * g + nc;
        if (blocked_[v] || dist[v] != kInf) continue;
        dist[v] = dist[u] + 1;
        queue_[tail++] = v;
      }
    }
  }

  // Greedy coalition assignment of free agents to uncommitted foods.
  void AssignFree(const LbfEnv& env) {
    const LbfConfig& c = env.config();
    const int p = c.num_agents, g = c.grid_size;
    const auto& agents = env.agents();
    const auto& foods = env.foods();
    for (;;) {
      std::vector<int> free_agents;
      for (int i = 0; i < p; ++i) {
        if (commit_of_[i] < 0) free_agents.push_back(i);
      }
      if (free_agents.empty()) return;
      std::vector<uint8_t> taken(static_cast<size_t>(g) * g, 0);
      std::vector<uint8_t> food_committed(foods.size(), 0);
      for (const Coalition& co : commits_) {
        food_committed[co.food] = 1;
        for (int cell : co.cells) taken[cell] = 1;
      }
      Coalition best;
      std::array<int, 3> best_key = {kInf, kInf, kInf};
      for (size_t f = 0; f < foods.size(); ++f) {
        if (foods[f].eaten || food_committed[f]) continue;
        std::vector<int> cells;
        const int fr = foods[f].row, fc = foods[f].col;
        for (int d = 1; d <= 4; ++d) {
          const int r = fr + kLbfActionRowDelta[d],
                    cc = fc + kLbfActionColDelta[d];
          if (r < 0 || cc < 0 || r >= g || cc >= g) continue;
          const int v = r * g + cc;
          if (!blocked_[v] && !taken[v]) cells.push_back(v);
        }
        Coalition co;
        std::array<int, 3> key;
        if (BestCoalition(env, static_cast<int>(f), free_agents, cells, &co,
                          &key) &&
            key < best_key) {
          best_key = key;
          best = co;
        }
      }
      if (best.food < 0) return;
      commits_.push_back(best);
      for (int a : best.agents)
        commit_of_[a] = static_cast<int>(commits_.size()) - 1;
      (void)agents;
    }
  }

  // Cheapest subset (size <= #cells) of `free_agents` with level sum >= the
  // food level, with the best assignment of members to `cells`.
  bool BestCoalition(const LbfEnv& env, int food,
                     const std::vector<int>& free_agents,
                     const std::vector<int>& cells, Coalition* out,
                     std::array<int, 3>* key) {
    const int g = env.config().grid_size;
    const int need = env.foods()[food].level;
    const int n = static_cast<int>(free_agents.size());
    const int max_size = std::min<int>(static_cast<int>(cells.size()), n);
    bool found = false;
    std::array<int, 3> best = {kInf, kInf, kInf};
    std::vector<int> members;
    // Enumerate subsets by bitmask when small, else only singletons..triples
    // over the first 16 free agents (never needed for the paper's sizes).
    const int m = std::min(n, 16);
    for (uint32_t mask = 1; mask < (1u << m); ++mask) {
      const int size = __builtin_popcount(mask);
      if (size > max_size) continue;
      int level = 0;
      members.clear();
      for (int b = 0; b < m; ++b) {
        if (mask & (1u << b)) {
          members.push_back(free_agents[b]);
          level += env.agents()[free_agents[b]].level;
        }
      }
      if (level < need) continue;
      // Best assignment of members to distinct cells: try all injections.
      std::vector<int> perm(cells.size());
      for (size_t k = 0; k < perm.size(); ++k) perm[k] = static_cast<int>(k);
      std::sort(perm.begin(), perm.end());
      do {
        int worst = 0, total = 0;
        for (int s = 0; s < size && worst < kInf; ++s) {
          const int d =
              dist_[static_cast<size_t>(members[s]) * g * g + cells[perm[s]]];
          worst = std::max(worst, d);
          total += d < kInf ? d : 0;
        }
        if (worst >= kInf) continue;
        const std::array<int, 3> k = {worst, size, total};
        if (k < best) {
          best = k;
          found = true;
          out->food = food;
          out->agents = members;
          out->cells.assign(size, 0);
          for (int s = 0; s < size; ++s) out->cells[s] = cells[perm[s]];
        }
      } while (std::next_permutation(perm.begin(), perm.end()));
    }
    *key = best;
    return found;
  }

  // A shortest-path step from cur toward goal, legal and not targeted.
  int32_t StepToward(int g, int cur, int goal, const uint8_t* m, Rng& rng) {
    Bfs(g, goal, scratch_.data());
    const int here = scratch_[cur];
    int options[4], n = 0;
    for (int d = 1; d <= 4; ++d) {
      if (!m[d]) continue;
      const int v = cur + kLbfActionRowDelta[d] * g + kLbfActionColDelta[d];
      if (targeted_[v]) continue;
      if (scratch_[v] < here) options[n++] = d;
    }
    if (n == 0) return kNoop;
    return options[n == 1 ? 0 : rng.Below(n)];
  }

  int32_t SideStep(int g, int cur, const uint8_t* m, Rng& rng,
                   bool avoid_reserved) {
    int options[4], n = 0;
    for (int d = 1; d <= 4; ++d) {
      if (!m[d]) continue;
      const int v = cur + kLbfActionRowDelta[d] * g + kLbfActionColDelta[d];
      if (targeted_[v] || (avoid_reserved && reserved_[v])) continue;
      options[n++] = d;
    }
    if (n == 0) return kNoop;
    return options[rng.Below(n)];
  }

  int last_step_ = 0;
  std::vector<Coalition> commits_;
  std::vector<int> commit_of_;
  std::vector<int> stuck_, last_pos_;
  std::vector<int> dist_;     // [P, G*G] from each agent
  std::vector<int> scratch_;  // [G*G]
  std::vector<int> queue_;
  std::vector<uint8_t> mask_, blocked_, reserved_, targeted_;
};

}  // namespace

std::unique_ptr<Policy> MakeLbfExpert() {
  return std::make_unique<LbfExpert>();
}

}  // namespace mtmarl::envs::lbf
