// File: envs/connector/connector_expert.cc
#include "envs/connector/connector_expert.h"

#include <algorithm>
#include <cstdlib>
#include <utility>

#include "common/logging.h"

namespace mtmarl::envs {
namespace {

const ConnectorEnv& AsConnector(const Env& env) {
  const auto* connector = dynamic_cast<const ConnectorEnv*>(&env);
  MT_CHECK(connector != nullptr)
      << "ConnectorExpert needs a ConnectorEnv, got family "
      << env.spec().family;
  return *connector;
}

int Manhattan(const ConnectorEnv& env, int k) {
  const ConnectorEnv::Cell h = env.position(k), t = env.target(k);
  return std::abs(h.row - t.row) + std::abs(h.col - t.col);
}

}  // namespace

std::unique_ptr<Policy> MakeConnectorExpert(ConnectorExpertConfig config) {
  return std::make_unique<ConnectorExpert>(config);
}

void ConnectorExpert::Prepare(const ConnectorEnv& env) {
  const int cells = env.padded_width() * env.padded_width();
  if (env.num_agents() != n_ || cells != cells_) {
    n_ = env.num_agents();
    cells_ = cells;
    reserved_.assign(cells_, -1);
    stamp_.assign(cells_, 0);
    parent_.assign(cells_, -1);
    queue_.assign(cells_, 0);
    generation_ = 0;
  }
  paths_.assign(n_, {});
  cursor_.assign(n_, 0);
  std::fill(reserved_.begin(), reserved_.end(), static_cast<int16_t>(-1));
}

void ConnectorExpert::Reset(const Env& env) {
  const ConnectorEnv& connector = AsConnector(env);
  Prepare(connector);
  FullPlan(connector);
  last_step_ = connector.step_count();
}

std::vector<int> ConnectorExpert::PlannedPath(int agent) const {
  if (agent < 0 || agent >= n_ || paths_[agent].empty()) return {};
  return std::vector<int>(paths_[agent].begin() + cursor_[agent],
                          paths_[agent].end());
}

int ConnectorExpert::num_routed() const {
  int routed = 0;
  for (const auto& p : paths_) routed += !p.empty();
  return routed;
}

std::vector<int> ConnectorExpert::ActiveByDistance(
    const ConnectorEnv& env) const {
  std::vector<int> order;
  for (int k = 0; k < n_; ++k) {
    if (!env.connected(k)) order.push_back(k);
  }
  std::stable_sort(order.begin(), order.end(), [&](int a, int b) {
    return Manhattan(env, a) < Manhattan(env, b);
  });
  return order;
}

bool ConnectorExpert::Route(const ConnectorEnv& env, int k,
                            std::vector<int>* path) {
  if (++generation_ == 0) {
    std::fill(stamp_.begin(), stamp_.end(), 0u);
    generation_ = 1;
  }
  const std::vector<uint8_t>& grid = env.padded_grid();
  const int src = env.head_index(k), dst = env.target_index(k);
  if (src == dst) return false;
  int head = 0, tail = 0;
  queue_[tail++] = src;
  stamp_[src] = generation_;
  parent_[src] = -1;
  while (head < tail) {
    const int c = queue_[head++];
    for (int a = 1; a < kConnectorNumActions; ++a) {
      const int d = c + env.move_offset(a);
      if (stamp_[d] == generation_) continue;
      if (d == dst) {
        parent_[d] = c;
        path->clear();
        for (int x = d; x >= 0; x = parent_[x]) path->push_back(x);
        std::reverse(path->begin(), path->end());
        return true;
      }
      if (grid[d] != kConnectorEmpty) continue;
      const int owner = reserved_[d];
      if (owner >= 0 && owner != k) continue;
      stamp_[d] = generation_;
      parent_[d] = c;
      queue_[tail++] = d;
    }
  }
  return false;
}

void ConnectorExpert::Reserve(const std::vector<int>& path, int k) {
  for (size_t i = 1; i < path.size(); ++i)
    reserved_[path[i]] = static_cast<int16_t>(k);
}

void ConnectorExpert::Release(const std::vector<int>& path) {
  for (size_t i = 1; i < path.size(); ++i) reserved_[path[i]] = -1;
}

ConnectorExpert::Plan ConnectorExpert::Prioritised(
    const ConnectorEnv& env, const std::vector<int>& order, int* first_failed) {
  Plan plan;
  plan.paths.assign(n_, {});
  *first_failed = -1;
  std::vector<int> path;
  for (int k : order) {
    if (Route(env, k, &path)) {
      plan.paths[k] = path;
      Reserve(path, k);
      ++plan.routed;
      plan.length += static_cast<int>(path.size()) - 1;
    } else if (*first_failed < 0) {
      *first_failed = k;
    }
  }
  for (const auto& p : plan.paths) Release(p);
  return plan;
}

void ConnectorExpert::Improve(const ConnectorEnv& env,
                              const std::vector<int>& order, Plan* plan) {
  for (int k = 0; k < n_; ++k) Reserve(plan->paths[k], k);
  std::vector<int> path;
  for (int round = 0; round < config_.improvement_rounds; ++round) {
    bool changed = false;
    for (int k : order) {
      std::vector<int>& current = plan->paths[k];
      Release(current);
      if (Route(env, k, &path) &&
          (current.empty() || path.size() < current.size())) {
        current = path;
        changed = true;
      }
      Reserve(current, k);
    }
    if (!changed) break;
  }
  plan->routed = 0;
  plan->length = 0;
  for (const auto& p : plan->paths) {
    Release(p);
    if (!p.empty()) {
      ++plan->routed;
      plan->length += static_cast<int>(p.size()) - 1;
    }
  }
}

void ConnectorExpert::FullPlan(const ConnectorEnv& env) {
  ++num_full_plans_;
  // The incumbent: what is left of the current plan.
  Plan incumbent;
  incumbent.paths.assign(n_, {});
  for (int k = 0; k < n_; ++k) {
    if (!paths_[k].empty()) {
      incumbent.paths[k].assign(paths_[k].begin() + cursor_[k],
                                paths_[k].end());
      ++incumbent.routed;
      incumbent.length += static_cast<int>(incumbent.paths[k].size()) - 1;
    }
    Release(paths_[k]);
  }

  const std::vector<int> order = ActiveByDistance(env);
  const int active = static_cast<int>(order.size());
  int failed = -1;
  Plan best = Prioritised(env, order, &failed);
  std::vector<int> best_order = order;
  // Promote the first agent that failed, repeatedly.
  std::vector<int> current = order;
  for (int p = 0;
       p < config_.max_promotions && failed >= 0 && best.routed < active; ++p) {
    auto it = std::find(current.begin(), current.end(), failed);
    std::rotate(current.begin(), it, it + 1);
    Plan candidate = Prioritised(env, current, &failed);
    if (candidate.BetterThan(best)) {
      best = std::move(candidate);
      best_order = current;
    }
  }
  // Deterministic shuffles (fixed seed: the expert is a function of the state).
  Rng shuffle_rng(0xC011EC7u, static_cast<uint64_t>(env.step_count()));
  for (int s = 0; s < config_.num_shuffles && best.routed < active; ++s) {
    std::vector<int> shuffled = order;
    std::shuffle(shuffled.begin(), shuffled.end(), shuffle_rng);
    Plan candidate = Prioritised(env, shuffled, &failed);
    if (candidate.BetterThan(best)) {
      best = std::move(candidate);
      best_order = shuffled;
    }
  }
  Improve(env, best_order, &best);

  // The generator's walk solution: disjoint by construction, usually long.
  if (config_.use_generator_solution && best.routed < active &&
      env.step_count() == 0) {
    Plan walk;
    walk.paths.assign(n_, {});
    bool valid = true;
    const std::vector<uint8_t>& grid = env.padded_grid();
    for (int k = 0; k < n_ && valid; ++k) {
      if (env.connected(k)) continue;
      const std::vector<ConnectorEnv::Cell> cells = env.GeneratorSolution(k);
      if (cells.size() < 2) {
        valid = false;
        break;
      }
      for (const auto& cell : cells)
        walk.paths[k].push_back(env.Index(cell.row, cell.col));
      if (walk.paths[k].front() != env.head_index(k) ||
          walk.paths[k].back() != env.target_index(k)) {
        valid = false;
      }
      for (size_t i = 1; valid && i + 1 < walk.paths[k].size(); ++i) {
        valid = grid[walk.paths[k][i]] == kConnectorEmpty;
      }
    }
    if (valid) {
      Improve(env, order, &walk);
      if (walk.BetterThan(best)) best = std::move(walk);
    }
  }

  Plan& chosen = incumbent.BetterThan(best) ? incumbent : best;
  paths_ = std::move(chosen.paths);
  std::fill(cursor_.begin(), cursor_.end(), 0);
  for (int k = 0; k < n_; ++k) Reserve(paths_[k], k);
}

bool ConnectorExpert::PlanStillValid(const ConnectorEnv& env, int k) {
  std::vector<int>& path = paths_[k];
  const int head = env.head_index(k);
  int& cursor = cursor_[k];
  if (cursor + 1 < static_cast<int>(path.size()) && path[cursor + 1] == head) {
    ++cursor;
  } else if (path[cursor] != head) {
    return false;
  }
  const std::vector<uint8_t>& grid = env.padded_grid();
  const uint8_t own_target = static_cast<uint8_t>(ConnectorTargetValue(k));
  for (size_t i = cursor + 1; i < path.size(); ++i) {
    const uint8_t v = grid[path[i]];
    if (v != kConnectorEmpty && v != own_target) return false;
  }
  return cursor + 1 < static_cast<int>(path.size());
}

int32_t ConnectorExpert::ActionTowards(const ConnectorEnv& env, int from,
                                       int to) const {
  for (int a = 1; a < kConnectorNumActions; ++a) {
    if (from + env.move_offset(a) == to) return a;
  }
  return kConnectorNoop;
}

int32_t ConnectorExpert::TrapMove(const ConnectorEnv& env, int k) const {
  const std::vector<uint8_t>& grid = env.padded_grid();
  const int head = env.head_index(k);
  int32_t best = kConnectorNoop;
  int best_free = 5;
  for (int a = 1; a < kConnectorNumActions; ++a) {
    const int c = head + env.move_offset(a);
    if (!env.CanEnter(k, c)) continue;
    if (c == env.target_index(k)) return a;
    if (reserved_[c] >= 0 && reserved_[c] != k) continue;
    int free = 0;
    for (int b = 1; b < kConnectorNumActions; ++b) {
      const int d = c + env.move_offset(b);
      free += d != head && grid[d] == kConnectorEmpty && reserved_[d] < 0;
    }
    if (free < best_free) {
      best_free = free;
      best = a;
    }
  }
  return best;
}

void ConnectorExpert::Act(const Env& env, Rng& rng,
                          absl::Span<int32_t> actions) {
  const ConnectorEnv& connector = AsConnector(env);
  const int cells = connector.padded_width() * connector.padded_width();
  if (connector.num_agents() != n_ || cells != cells_ ||
      connector.step_count() < last_step_ ||
      static_cast<int>(paths_.size()) != n_) {
    Reset(env);  // a new episode without Reset(), or another env
  }
  // Follow the plan; collect the agents that left it.
  std::vector<int> invalid;
  for (int k = 0; k < n_; ++k) {
    if (paths_[k].empty()) continue;
    if (connector.connected(k) || !PlanStillValid(connector, k)) {
      Release(paths_[k]);
      paths_[k].clear();
      cursor_[k] = 0;
      if (!connector.connected(k)) invalid.push_back(k);
    }
  }
  if (!invalid.empty()) {
    std::stable_sort(invalid.begin(), invalid.end(), [&](int a, int b) {
      return Manhattan(connector, a) < Manhattan(connector, b);
    });
    bool failed = false;
    std::vector<int> path;
    for (int k : invalid) {
      if (Route(connector, k, &path)) {
        paths_[k] = path;
        cursor_[k] = 0;
        Reserve(path, k);
      } else {
        failed = true;
      }
    }
    if (failed)
      FullPlan(connector);  // keeps the incumbent unless it routes more
  }
  for (int k = 0; k < n_; ++k) {
    if (connector.agent_done(k)) {
      actions[k] = kConnectorNoop;
    } else if (!paths_[k].empty()) {
      actions[k] = ActionTowards(connector, paths_[k][cursor_[k]],
                                 paths_[k][cursor_[k] + 1]);
    } else {
      actions[k] = TrapMove(connector, k);
    }
  }
  last_step_ = connector.step_count();
}

}  // namespace mtmarl::envs
