#include "envs/smax/smax_expert.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "envs/smax/smax_env.h"

namespace mtmarl::envs {
namespace {

constexpr float kDirX[4] = {0.f, 1.f, 0.f, -1.f};
constexpr float kDirY[4] = {1.f, 0.f, -1.f, 0.f};

float Dist(const SmaxEnv& s, int a, int b) {
  const float dx = s.x(a) - s.x(b), dy = s.y(a) - s.y(b);
  return std::sqrt(dx * dx + dy * dy);
}

class SmaxExpert : public Policy {
 public:
  explicit SmaxExpert(const SmaxExpertConfig& config) : config_(config) {}

  void Act(const Env& env, Rng& /*rng*/, absl::Span<int32_t> actions) override {
    std::fill(actions.begin(), actions.end(), kSmaxStopAction);
    const auto* s = dynamic_cast<const SmaxEnv*>(&env);
    if (s == nullptr) return;
    const int n = s->num_allies(), m = s->num_enemies();

    // Engagement: some enemy is within sight of some living ally.
    bool engaged = false;
    float cx = 0.f, cy = 0.f;
    int living = 0;
    for (int a = 0; a < n; ++a) {
      if (!s->alive(a)) continue;
      cx += s->x(a);
      cy += s->y(a);
      ++living;
      for (int e = n; e < n + m && !engaged; ++e) {
        engaged = s->alive(e) && Dist(*s, a, e) < s->sight_range(a);
      }
    }
    if (living == 0 || !engaged) return;  // hold formation
    cx /= living;
    cy /= living;

    // Team target: lowest (health, distance to the centroid).
    int target = -1;
    float best_hp = std::numeric_limits<float>::max(), best_d = best_hp;
    for (int e = n; e < n + m; ++e) {
      if (!s->alive(e)) continue;
      const float dx = s->x(e) - cx, dy = s->y(e) - cy;
      const float d = std::sqrt(dx * dx + dy * dy);
      if (s->health(e) < best_hp || (s->health(e) == best_hp && d < best_d)) {
        best_hp = s->health(e);
        best_d = d;
        target = e;
      }
    }
    if (target < 0) return;

    const SmaxConfig& c = s->config();
    const float dt = c.time_per_step;
    const int ticks = c.world_steps_per_env_step;
    const float step_len =
        c.unit_types[0].speed * dt * static_cast<float>(ticks);
    // An ally fires during this step iff its cooldown reaches 0 within it.
    const float fire_window = dt * static_cast<float>(ticks - 1);
    for (int e = 0; e < n + m; ++e) planned_[e] = 0.f;
    for (int a = 0; a < n; ++a) {
      if (!s->alive(a)) continue;
      const float range = s->attack_range(a);
      const bool ready = s->cooldown(a) <= fire_window;
      // Refinement: a hurt ally that an enemy in range is aiming at, and that
      // cannot fire during this step anyway, steps back out of its reach.
      if (config_.retreat_hurt && s->health(a) <= config_.retreat_health &&
          !ready) {
        int threat = -1;
        for (int e = 0; e < m; ++e) {
          const int u = n + e;
          if (s->alive(u) && s->enemy_sticky_target(e) == a &&
              Dist(*s, a, u) < s->attack_range(u) + step_len) {
            threat = u;
            break;
          }
        }
        if (threat >= 0) {
          const int dir = BestDirection(*s, a, s->x(a) - s->x(threat),
                                        s->y(a) - s->y(threat), step_len);
          if (dir >= 0) {
            actions[a] = dir;
            continue;
          }
        }
      }
      // Focus fire without overkill: a ready ally shoots the team target
      // unless the shots already planned this step kill it; then the
      // weakest other enemy in range that still needs damage.
      int choice = -1;
      if (Dist(*s, a, target) < range &&
          (!ready || !config_.allocate ||
           planned_[target] < s->health(target))) {
        choice = target;
      } else {
        int fallback = -1;
        for (int e = n; e < n + m; ++e) {
          if (!s->alive(e) || !(Dist(*s, a, e) < range)) continue;
          if (fallback < 0 || s->health(e) < s->health(fallback)) fallback = e;
          if (ready && config_.allocate && planned_[e] >= s->health(e))
            continue;
          if (choice < 0 || s->health(e) < s->health(choice) ||
              (s->health(e) == s->health(choice) &&
               Dist(*s, a, e) < Dist(*s, a, choice))) {
            choice = e;
          }
        }
        if (choice < 0) choice = fallback;
      }
      if (choice >= 0) {
        if (ready)
          planned_[choice] += s->config().unit_types[s->unit_type(a)].attack;
        actions[a] = kSmaxNumMoveActions + (choice - n);
        continue;
      }
      // Pre-aim: an enemy that is walking (not shooting) and will likely
      // enter range during this step gets shot the moment it does, before
      // it can answer (its action this step is a move).
      if (config_.pre_aim) {
        int best = -1;
        float best_d = range + step_len;
        for (int e = n; e < n + m; ++e) {
          if (!s->alive(e) || s->prev_attack(e) != 0) continue;
          const float d = Dist(*s, a, e);
          if (d < best_d) {
            best_d = d;
            best = e;
          }
        }
        if (best >= 0) {
          actions[a] = kSmaxNumMoveActions + (best - n);
          continue;
        }
      }
      if (!config_.advance) continue;
      const int dir = BestDirection(*s, a, s->x(target) - s->x(a),
                                    s->y(target) - s->y(a), step_len);
      if (dir >= 0) actions[a] = dir;
    }
  }

 private:
  // The cardinal direction with the largest dot product with (vx, vy) whose
  // end point stays wall_margin away from the border; -1 if none of the
  // directions with a positive dot product is safe.
  int BestDirection(const SmaxEnv& s, int a, float vx, float vy,
                    float step_len) const {
    const SmaxConfig& c = s.config();
    int best = -1;
    float best_dot = 0.f;
    for (int d = 0; d < 4; ++d) {
      const float dot = kDirX[d] * vx + kDirY[d] * vy;
      if (dot <= best_dot) continue;
      const float nx = s.x(a) + kDirX[d] * step_len,
                  ny = s.y(a) + kDirY[d] * step_len;
      const float mg = config_.wall_margin;
      if (nx < mg || ny < mg || nx > c.map_width - mg || ny > c.map_height - mg)
        continue;
      best = d;
      best_dot = dot;
    }
    return best;
  }

  SmaxExpertConfig config_;
  float planned_[128] = {};  // damage planned per unit this step
};

}  // namespace

std::unique_ptr<Policy> MakeSmaxExpert(const SmaxExpertConfig& config) {
  return std::make_unique<SmaxExpert>(config);
}

}  // namespace mtmarl::envs
