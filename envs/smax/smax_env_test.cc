// Tests of SmaxEnv: the upstream golden cases (docs/envs-smax.md,
// 'Verification'; SX-1, SX-4, SX-5, SX-7 in both modes), rule tests on
// hand-placed states, determinism, JSON round trip and bad input, and "no heap
// allocation per step".
#include "envs/smax/smax_env.h"

#include <cmath>
#include <fstream>
#include <functional>
#include <sstream>
#include <vector>

#include "common/rng.h"
#include "common/status_matchers.h"
#include "envs/core/alloc_counter_for_test.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::envs {
namespace {

using ::mtmarl::testing::IsOk;
using ::mtmarl::testing::StatusIs;
using ::testing::ElementsAre;
using ::testing::ElementsAreArray;
using ::testing::FloatNear;
using ::testing::HasSubstr;
using ::testing::Pointwise;

constexpr int kStop = 4;

// The upstream test environment (docs/envs-smax.md, 'Verification',
// test_smax.py create_env).
SmaxConfig GoldenConfig() {
  SmaxConfig c;
  c.num_allies = 5;
  c.num_enemies = 5;
  c.won_battle_bonus = 5.f;
  SmaxUnitType& t = c.unit_types[0];
  t.speed = 5.f;
  t.health = 1.f;
  t.attack = 0.02f;
  t.weapon_cooldown = 0.2f;
  t.attack_range = 3.f;
  t.sight_range = 4.f;
  return c;
}

SmaxConfig Marines(int n, int m) {
  SmaxConfig c;
  c.num_allies = n;
  c.num_enemies = m;
  return c;
}

std::unique_ptr<SmaxEnv> Make(const SmaxConfig& c, uint64_t seed = 1) {
  auto env = SmaxEnv::Create(c);
  EXPECT_THAT(env.status(), IsOk());
  (*env)->Seed(seed, 0);
  (*env)->Reset();
  return std::move(env).value();
}

struct Unit {
  float x, y;
  float health = -1.f;  // < 0: full health
};

// Parking spot for units a test does not use: far apart, away from walls.
Unit Park(const SmaxEnv& env, int u) {
  const bool ally = u < env.num_allies();
  const int k = ally ? u : u - env.num_allies();
  return {ally ? 3.f : 29.f, 3.f + 1.5f * k};
}

// Hand-places every unit (positions, health) through the scenario JSON.
void Place(SmaxEnv& env, const std::vector<Unit>& units) {
  ASSERT_EQ(static_cast<int>(units.size()), env.num_units());
  nlohmann::json j = env.ToJson();
  for (int u = 0; u < env.num_units(); ++u) {
    nlohmann::json& o = j["state"]["units"][u];
    o["pos"] = {units[u].x, units[u].y};
    const float hp =
        units[u].health < 0.f ? env.max_health(u) : units[u].health;
    o["health"] = hp;
    o["alive"] = hp > 0.f;
  }
  ASSERT_THAT(env.FromJson(j), IsOk());
}

// Places the listed units, parks the rest.
void PlaceSome(SmaxEnv& env, const std::vector<std::pair<int, Unit>>& placed) {
  std::vector<Unit> units;
  for (int u = 0; u < env.num_units(); ++u) units.push_back(Park(env, u));
  for (const auto& [u, unit] : placed) units[u] = unit;
  Place(env, units);
}

StepResult StepBoth(SmaxEnv& env, std::vector<int32_t> allies,
                    std::vector<int32_t> enemies,
                    std::vector<float>* rewards_out = nullptr) {
  std::vector<float> rewards(env.num_allies());
  StepResult r;
  env.StepWithEnemyActions(allies, enemies, absl::MakeSpan(rewards), &r);
  if (rewards_out) *rewards_out = rewards;
  return r;
}

std::vector<int32_t> All(int n, int a) { return std::vector<int32_t>(n, a); }

float Dist(const SmaxEnv& env, int a, int b) {
  return std::hypot(env.x(a) - env.x(b), env.y(a) - env.y(b));
}

std::vector<float> Obs(const SmaxEnv& env, int unit) {
  std::vector<float> o(kSmaxUnitFeatures * (env.num_units() - 1) +
                       kSmaxOwnFeatures);
  env.WriteUnitObservation(unit, absl::MakeSpan(o));
  return o;
}

// ---------------------------------------------------------------- golden --

TEST(SmaxGolden, SX1MovementActions) {
  const float expected[4][2] = {
      {16.f, 18.5f}, {18.5f, 16.f}, {16.f, 13.5f}, {13.5f, 16.f}};
  for (int a = 0; a < 4; ++a) {
    auto env = Make(GoldenConfig());
    PlaceSome(*env, {{0, {16.f, 16.f}}});
    std::vector<int32_t> allies = All(5, kStop);
    allies[0] = a;
    StepBoth(*env, allies, All(5, kStop));
    EXPECT_FLOAT_EQ(env->x(0), expected[a][0]) << "action " << a;
    EXPECT_FLOAT_EQ(env->y(0), expected[a][1]) << "action " << a;
  }
  // Marines: 8 ticks x 3.15/16 = 1.575 per env step.
  auto env = Make(Marines(2, 2));
  PlaceSome(*env, {{0, {16.f, 16.f}}});
  StepBoth(*env, {1, kStop}, All(2, kStop));
  EXPECT_NEAR(env->x(0), 16.f + 1.575f, 1e-5);
}

TEST(SmaxGolden, SX4TimeLimitCheckedBeforeIncrement) {
  auto env = Make(GoldenConfig());
  PlaceSome(*env, {});
  nlohmann::json j = env->ToJson();
  j["state"]["step"] = 99;
  ASSERT_THAT(env->FromJson(j), IsOk());
  StepResult r = StepBoth(*env, All(5, kStop), All(5, kStop));
  EXPECT_FALSE(r.terminated || r.truncated);
  EXPECT_EQ(env->step_count(), 100);
  r = StepBoth(*env, All(5, kStop), All(5, kStop));  // step == 100 -> done
  EXPECT_TRUE(r.truncated);
  EXPECT_FALSE(r.terminated);
  EXPECT_EQ(env->step_count(), 101);
  EXPECT_EQ(env->spec().time_limit, 101);
}

TEST(SmaxGolden, SX5ObservationLayout) {
  auto env = Make(GoldenConfig());
  const float ax[5] = {8, 9, 8, 7, 9}, ay[5] = {16, 17, 18, 17, 15};
  std::vector<Unit> units;
  for (int i = 0; i < 5; ++i) units.push_back({ax[i], ay[i]});
  for (int i = 0; i < 5; ++i) units.push_back({ax[i] + 16.f, ay[i]});
  Place(*env, units);
  std::vector<float> obs(5 * env->spec().obs_dim);
  env->WriteObservations(absl::MakeSpan(obs));
  std::vector<float> first(obs.begin(), obs.begin() + 13);
  EXPECT_THAT(first,
              ElementsAre(1, 0.25f, 0.25f, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0));
  std::vector<float> enemy_block(obs.begin() + 4 * 13, obs.begin() + 5 * 13);
  EXPECT_THAT(enemy_block, ElementsAreArray(std::vector<float>(13, 0.f)));
  std::vector<float> own(obs.begin() + 9 * 13, obs.begin() + 9 * 13 + 10);
  EXPECT_THAT(own, ElementsAre(1, 0.25f, 0.5f, 0, 1, 0, 0, 0, 0, 0));
  // enemy_0 sees its own team from the last index down: enemy_4 first.
  std::vector<float> e0 = Obs(*env, 5);
  EXPECT_THAT(std::vector<float>(e0.begin(), e0.begin() + 13),
              ElementsAre(1, 0.25f, -0.25f, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0));
}

// SX-7: only ally_0 and enemy_0 alive (health 0.5) on stacks of dead units.
struct Sx7 {
  std::vector<float> ally0, enemy0, teams;
  std::vector<float> dead_ally_pos;
};
Sx7 RunSx7(bool head) {
  SmaxConfig c = GoldenConfig();
  c.head_semantics = head;
  auto env = Make(c);
  std::vector<Unit> units;
  for (int i = 0; i < 5; ++i) units.push_back({8.f, 16.f, i == 0 ? 0.5f : 0.f});
  for (int i = 0; i < 5; ++i)
    units.push_back({24.f, 16.f, i == 0 ? 0.5f : 0.f});
  Place(*env, units);
  // Dead units "play" other moves; only legacy lets them move and push.
  StepBoth(*env, {0, 1, 2, 3, 1}, {2, 0, 1, 3, 0});
  std::vector<float> ws(env->world_state_dim());
  env->WriteWorldState(absl::MakeSpan(ws));
  Sx7 r;
  r.ally0.assign(ws.begin(), ws.begin() + 10);
  r.enemy0.assign(ws.begin() + 50, ws.begin() + 60);
  r.teams.assign(ws.begin() + 100, ws.begin() + 110);
  r.dead_ally_pos = {env->x(1), env->y(1)};
  return r;
}

TEST(SmaxGolden, SX7WorldStateHeadSemantics) {
  const Sx7 r = RunSx7(/*head=*/true);
  EXPECT_THAT(r.ally0, Pointwise(FloatNear(1e-5),
                                 std::vector<float>{0.5f, 8.f, 18.5f, -0.5f, 1,
                                                    0, 0, 0, 0, 0}));
  EXPECT_THAT(r.enemy0, Pointwise(FloatNear(1e-5),
                                  std::vector<float>{0.5f, 24.f, 13.5f, -0.5f,
                                                     1, 0, 0, 0, 0, 0}));
  EXPECT_THAT(r.teams, ElementsAre(0, 0, 0, 0, 0, 1, 1, 1, 1, 1));
  EXPECT_THAT(r.dead_ally_pos,
              ElementsAre(8.f, 16.f));  // dead units never move
}

TEST(SmaxGolden, SX7LegacyDeadUnitsMoveAndPush) {
  const Sx7 r = RunSx7(/*head=*/false);
  EXPECT_FLOAT_EQ(r.ally0[0], 0.5f);
  EXPECT_FLOAT_EQ(r.ally0[3], -0.5f);
  // Pushed by the dead units that walked off the stack: not (8, 18.5).
  EXPECT_GT(std::hypot(r.ally0[1] - 8.f, r.ally0[2] - 18.5f), 0.05f);
  EXPECT_GT(std::hypot(r.enemy0[1] - 24.f, r.enemy0[2] - 13.5f), 0.05f);
  EXPECT_NE(r.dead_ally_pos[0], 8.f);  // the dead ally_1 walked +x
}

// ----------------------------------------------------------------- rules --

TEST(SmaxRules, AttackRangeIsStrict) {
  for (const float d : {4.9f, 5.0f}) {
    auto env = Make(Marines(3, 3));
    PlaceSome(*env, {{0, {10.f, 16.f}}, {3, {10.f + d, 16.f}}});
    std::vector<uint8_t> mask(3 * env->spec().num_actions);
    env->WriteActionMasks(absl::MakeSpan(mask));
    EXPECT_EQ(mask[5], d < 5.f ? 1 : 0) << d;
    StepBoth(*env, {5, kStop, kStop}, All(3, kStop));
    EXPECT_FLOAT_EQ(env->health(3), d < 5.f ? 36.f : 45.f) << d;
  }
}

TEST(SmaxRules, CooldownLimitsFireRate) {
  auto env = Make(Marines(3, 3));
  PlaceSome(*env, {{0, {10.f, 16.f}}, {3, {13.f, 16.f}}});
  const float dt = 1.f / 16.f, base = 0.61f;
  StepBoth(*env, {5, kStop, kStop}, All(3, kStop));
  EXPECT_FLOAT_EQ(env->health(3),
                  36.f);  // one shot at tick 0, then cooling down
  // Set to base + U(-dt, 2dt) at tick 0, then 7 ticks of -dt.
  EXPECT_GE(env->cooldown(0), base - dt - 7 * dt - 1e-5f);
  EXPECT_LT(env->cooldown(0), base + 2 * dt - 7 * dt + 1e-5f);
  StepBoth(*env, {5, kStop, kStop}, All(3, kStop));
  EXPECT_FLOAT_EQ(env->health(3), 27.f);  // the second shot lands in step 2
  // A unit that never shoots keeps counting down, unclamped.
  EXPECT_FLOAT_EQ(env->cooldown(1), -16 * dt);
}

TEST(SmaxRules, DamageAddsUpAndKills) {
  auto env = Make(Marines(3, 3));
  PlaceSome(*env, {{0, {10.f, 16.f}},
                   {1, {10.f, 17.f}},
                   {2, {10.f, 19.f}},
                   {3, {13.f, 16.f}},
                   {4, {13.f, 18.f, 9.f}}});
  std::vector<float> rewards;
  StepResult r = StepBoth(*env, {5, 5, 6}, All(3, kStop), &rewards);
  EXPECT_FLOAT_EQ(env->health(3), 27.f);  // two shooters add up
  EXPECT_FLOAT_EQ(env->health(4), 0.f);   // health clamps at 0
  EXPECT_FALSE(env->alive(4));
  EXPECT_FALSE(r.terminated);
  const float expected = (18.f / 45.f + 9.f / 45.f) / 3.f;
  EXPECT_NEAR(r.team_reward, expected, 1e-6);
  EXPECT_THAT(rewards,
              ElementsAre(r.team_reward, r.team_reward, r.team_reward));
  // A dead target can no longer be shot, and appears as zeros / unmasked.
  std::vector<uint8_t> mask(3 * env->spec().num_actions);
  env->WriteActionMasks(absl::MakeSpan(mask));
  EXPECT_EQ(mask[6], 0);
  const std::vector<float> o = Obs(*env, 0);
  EXPECT_THAT(std::vector<float>(o.begin() + 3 * 13, o.begin() + 4 * 13),
              ElementsAreArray(std::vector<float>(13, 0.f)));
}

TEST(SmaxRules, DeadUnitsCannotShootAndOnlyStop) {
  auto env = Make(Marines(3, 3));
  PlaceSome(*env, {{0, {10.f, 16.f, 0.f}}, {3, {13.f, 16.f}}});
  std::vector<uint8_t> mask(3 * env->spec().num_actions);
  env->WriteActionMasks(absl::MakeSpan(mask));
  EXPECT_THAT(std::vector<uint8_t>(mask.begin(), mask.begin() + 8),
              ElementsAre(0, 0, 0, 0, 1, 0, 0, 0));
  StepBoth(*env, {5, kStop, kStop}, All(3, kStop));
  EXPECT_FLOAT_EQ(env->health(3), 45.f);
  // Its own block is all zeros.
  std::vector<float> o = Obs(*env, 0);
  EXPECT_THAT(std::vector<float>(o.end() - 10, o.end()),
              ElementsAreArray(std::vector<float>(10, 0.f)));
}

TEST(SmaxRules, PushApartSeparatesOverlappingLivingUnits) {
  for (const bool head : {false, true}) {
    SmaxConfig c = Marines(3, 3);
    c.head_semantics = head;
    auto env = Make(c);
    PlaceSome(*env, {{0, {10.f, 16.f}}, {1, {10.5f, 16.f}}});
    StepBoth(*env, All(3, kStop), All(3, kStop));
    // One pass moves each by 1/2 * 0.5 * (0.75 / 0.5 - 1): distance 0.75.
    EXPECT_NEAR(Dist(*env, 0, 1), 0.75f, 1e-4);
    EXPECT_NEAR(env->x(0) + env->x(1), 20.5f, 1e-4);  // symmetric
  }
}

TEST(SmaxRules, DeadUnitsInPushApartAndMovementPerMode) {
  for (const bool head : {false, true}) {
    SmaxConfig c = Marines(3, 3);
    c.head_semantics = head;
    auto env = Make(c);
    // ally_0 alive; ally_1 dead on top of it; ally_2 dead and walking +x.
    PlaceSome(
        *env,
        {{0, {10.f, 16.f}}, {1, {10.3f, 16.f, 0.f}}, {2, {5.f, 10.f, 0.f}}});
    StepBoth(*env, {kStop, kStop, 1}, All(3, kStop));
    if (head) {
      EXPECT_FLOAT_EQ(env->x(0), 10.f);
      EXPECT_FLOAT_EQ(env->x(1), 10.3f);
      EXPECT_FLOAT_EQ(env->x(2), 5.f);
    } else {
      EXPECT_LT(env->x(0), 10.f - 0.1f);   // pushed by the dead unit
      EXPECT_GT(env->x(1), 10.3f + 0.1f);  // the dead unit is pushed too
      EXPECT_NEAR(env->x(2), 5.f + 1.575f, 1e-5);
    }
  }
}

TEST(SmaxRules, WallsKillAndEnemyWallDeathsCountAsDamage) {
  auto env = Make(Marines(2, 2));
  PlaceSome(*env, {{0, {0.5f, 16.f}}, {2, {31.5f, 16.f}}});
  std::vector<float> rewards;
  StepResult r = StepBoth(*env, {3, kStop}, {kStop, kStop}, &rewards);
  // enemy_0 (unit 2) still alive: it did not move.
  EXPECT_FALSE(env->alive(0));
  EXPECT_FLOAT_EQ(env->x(0), 0.f);
  EXPECT_FLOAT_EQ(r.team_reward, 0.f);
  auto env2 = Make(Marines(2, 2));
  PlaceSome(*env2, {{2, {31.5f, 16.f}}});
  r = StepBoth(*env2, All(2, kStop), {1, kStop});
  EXPECT_FALSE(env2->alive(2));
  EXPECT_NEAR(r.team_reward, (45.f / 45.f) / 2.f, 1e-6);
  // With walls_cause_death = false the unit survives at the border.
  SmaxConfig c = Marines(2, 2);
  c.walls_cause_death = false;
  auto env3 = Make(c);
  PlaceSome(*env3, {{0, {0.5f, 16.f}}});
  StepBoth(*env3, {3, kStop}, All(2, kStop));
  EXPECT_TRUE(env3->alive(0));
}

TEST(SmaxRules, WinTerminatesWithBonusAndLossWithout) {
  auto env = Make(Marines(1, 1));
  PlaceSome(*env, {{0, {10.f, 16.f}}, {1, {13.f, 16.f, 9.f}}});
  StepResult r = StepBoth(*env, {5}, {kStop});
  EXPECT_TRUE(r.terminated);
  EXPECT_FALSE(r.truncated);
  EXPECT_NEAR(r.team_reward, 9.f / 45.f + 1.f, 1e-6);
  EXPECT_TRUE(env->episode_info().won);
  // Terminal state stays terminal until Reset().
  std::vector<float> rewards;
  r = StepBoth(*env, {5}, {kStop}, &rewards);
  EXPECT_TRUE(r.terminated);
  EXPECT_FLOAT_EQ(r.team_reward, 0.f);
  EXPECT_EQ(env->step_count(), 1);

  auto lost = Make(Marines(1, 1));
  PlaceSome(*lost, {{0, {10.f, 16.f, 9.f}}, {1, {13.f, 16.f}}});
  r = StepBoth(*lost, {kStop}, {5});  // enemy attack 5 + 0 hits ally N-1-0 = 0
  EXPECT_TRUE(r.terminated);
  EXPECT_FLOAT_EQ(r.team_reward, 0.f);
  EXPECT_FALSE(lost->episode_info().won);

  // Mutual wipe: a draw without bonus.
  auto draw = Make(Marines(1, 1));
  PlaceSome(*draw, {{0, {10.f, 16.f, 9.f}}, {1, {13.f, 16.f, 9.f}}});
  r = StepBoth(*draw, {5}, {5});
  EXPECT_TRUE(r.terminated);
  EXPECT_NEAR(r.team_reward, 9.f / 45.f, 1e-6);
  EXPECT_FALSE(draw->episode_info().won);
}

TEST(SmaxRules, EpisodeLastsMaxStepsPlusOneWithoutCombat) {
  SmaxConfig c = Marines(3, 3);
  c.enemy_shoots = false;
  auto env = Make(c, 7);
  std::vector<int32_t> stop = All(3, kStop);
  std::vector<float> rewards(3);
  StepResult r;
  int steps = 0;
  do {
    env->Step(stop, absl::MakeSpan(rewards), &r);
    ++steps;
  } while (!r.terminated && !r.truncated && steps < 500);
  EXPECT_EQ(steps, 101);
  EXPECT_TRUE(r.truncated);
  EXPECT_FALSE(r.terminated);
}

TEST(SmaxRules, EnemyAttackIndicesAreReversed) {
  auto env = Make(Marines(3, 3));
  PlaceSome(*env, {{0, {10.f, 16.f}},
                   {1, {10.f, 18.f}},
                   {2, {10.f, 14.f}},
                   {3, {13.f, 16.f}}});
  StepBoth(*env, All(3, kStop), {5, kStop, kStop});  // 5 + 0 -> ally 2
  EXPECT_FLOAT_EQ(env->health(2), 36.f);
  EXPECT_FLOAT_EQ(env->health(0), 45.f);
}

TEST(SmaxHeuristic, ShootsClosestAndSticksToTarget) {
  auto env = Make(Marines(3, 1));
  // ally_1 closest (3), ally_0 at 4; ally_2 out of range.
  PlaceSome(*env, {{0, {16.f, 16.f}},
                   {1, {17.f, 18.5f}},
                   {2, {10.f, 5.f}},
                   {3, {20.f, 16.f}}});
  std::vector<float> rewards(3);
  StepResult r;
  env->Step(All(3, kStop), absl::MakeSpan(rewards), &r);
  EXPECT_FLOAT_EQ(env->health(1), 36.f);
  EXPECT_FLOAT_EQ(env->health(0), 45.f);
  EXPECT_EQ(env->enemy_sticky_target(0), 1);
  // Move ally_0 closer than ally_1: the enemy keeps its target (sticky).
  nlohmann::json j = env->ToJson();
  j["state"]["units"][0]["pos"] = {18.5f, 16.f};
  ASSERT_THAT(env->FromJson(j), IsOk());
  for (int s = 0; s < 3; ++s)
    env->Step(All(3, kStop), absl::MakeSpan(rewards), &r);
  EXPECT_LT(env->health(1), 36.f);
  EXPECT_FLOAT_EQ(env->health(0), 45.f);
}

TEST(SmaxHeuristic, MarchesTowardMirroredPointWhenNothingVisible) {
  auto env = Make(Marines(1, 1));
  PlaceSome(*env, {{0, {4.f, 16.f}}, {1, {24.f, 16.5f}}});
  std::vector<float> rewards(1);
  StepResult r;
  env->Step({kStop}, absl::MakeSpan(rewards), &r);
  // Default target (32 - 24, 32 - 16.5) = (8, 15.5): largest component -x.
  EXPECT_NEAR(env->x(1), 24.f - 1.575f, 1e-5);
  EXPECT_FLOAT_EQ(env->y(1), 16.5f);
  const nlohmann::json h = env->ToJson()["state"]["heuristic"][0];
  EXPECT_FLOAT_EQ(h["default_target"][0].get<float>(), 8.f);
  EXPECT_FLOAT_EQ(h["default_target"][1].get<float>(), 15.5f);
}

TEST(SmaxObservation, LegacyRawVersusHeadNormalisedFeatures) {
  for (const bool head : {false, true}) {
    SmaxConfig c = Marines(2, 2);
    c.head_semantics = head;
    auto env = Make(c);
    PlaceSome(*env, {{0, {10.f, 16.f}}, {1, {10.f, 17.f}}, {2, {13.f, 16.f}}});
    StepBoth(*env, {5, kStop}, {kStop, kStop});  // ally_0 fires at enemy_0
    const std::vector<float> o = Obs(*env, 1);   // ally_1 sees ally_0 first
    const float cd = env->cooldown(0);
    ASSERT_GT(cd, 0.f);
    if (head) {
      EXPECT_FLOAT_EQ(o[5], 5.f / 6.f);  // 5 / (5 + M - 1)
      EXPECT_FLOAT_EQ(o[6], std::clamp(cd / 0.61f, 0.f, 1.f));
      EXPECT_FLOAT_EQ(o[o.size() - 10 + 3],
                      0.f);  // ally_1's own cd -0.5 clipped
    } else {
      EXPECT_FLOAT_EQ(o[5], 5.f);
      EXPECT_FLOAT_EQ(o[6], cd);
      EXPECT_FLOAT_EQ(o[o.size() - 10 + 3], -0.5f);
    }
    // Enemy block of ally_1 (distance sqrt(10) < 9): features relative / 9.
    EXPECT_NEAR(o[13 + 1], 3.f / 9.f, 1e-6);
    EXPECT_NEAR(o[13 + 2], -1.f / 9.f, 1e-6);
  }
}

TEST(SmaxSpec, ShapesFollowTheFormulas) {
  auto env = Make(Marines(10, 11));
  const EnvSpec& s = env->spec();
  EXPECT_EQ(s.family, "smax");
  EXPECT_EQ(s.num_agents, 10);
  EXPECT_EQ(s.obs_dim, 270);
  EXPECT_EQ(s.num_actions, 16);
  EXPECT_EQ(env->world_state_dim(), 252);
  ASSERT_EQ(s.blocks.size(), 3u);
  EXPECT_EQ(s.blocks[0].name, "allies");
  EXPECT_EQ(s.blocks[0].count, 9);
  EXPECT_EQ(s.blocks[1].name, "enemies");
  EXPECT_EQ(s.blocks[1].count, 11);
  EXPECT_EQ(s.blocks[2].name, "self");
  EXPECT_EQ(s.blocks[2].width, 10);
  int sum = 0;
  for (const ObsBlock& b : s.blocks) sum += b.count * b.width;
  EXPECT_EQ(sum, s.obs_dim);
}

TEST(SmaxReset, StandardSpawn) {
  auto env = Make(Marines(10, 11), 3);
  for (int u = 0; u < env->num_units(); ++u) {
    const float cx = u < 10 ? 8.f : 24.f;
    // U(-2, 2) plus at most a small push.
    EXPECT_LE(std::abs(env->x(u) - cx), 2.5f);
    EXPECT_LE(std::abs(env->y(u) - 16.f), 2.5f);
    EXPECT_FLOAT_EQ(env->health(u), 45.f);
    EXPECT_FLOAT_EQ(env->cooldown(u), 0.f);
  }
  EXPECT_EQ(env->step_count(), 0);
}

// ------------------------------------------------------ determinism, JSON --

std::vector<float> Rollout(SmaxEnv& env, uint64_t seed, int steps) {
  Rng rng(seed, 99);
  const int n = env.spec().num_agents, a = env.spec().num_actions;
  std::vector<int32_t> act(n);
  std::vector<float> rewards(n), obs(n * env.spec().obs_dim), trace;
  std::vector<uint8_t> mask(n * a);
  for (int t = 0; t < steps; ++t) {
    env.WriteActionMasks(absl::MakeSpan(mask));
    for (int i = 0; i < n; ++i) {
      int k;
      do {
        k = static_cast<int>(rng.Below(a));
      } while (!mask[i * a + k]);
      act[i] = k;
    }
    StepResult r;
    env.Step(act, absl::MakeSpan(rewards), &r);
    env.WriteObservations(absl::MakeSpan(obs));
    trace.insert(trace.end(), obs.begin(), obs.end());
    trace.push_back(r.team_reward);
    trace.push_back(r.terminated);
    trace.push_back(r.truncated);
    if (r.terminated || r.truncated) env.Reset();
  }
  return trace;
}

TEST(SmaxDeterminism, SameSeedSameTrajectoryAcrossResets) {
  auto a = Make(Marines(5, 6), 11), b = Make(Marines(5, 6), 11);
  EXPECT_EQ(Rollout(*a, 5, 300), Rollout(*b, 5, 300));
  auto c = Make(Marines(5, 6), 12);
  auto a2 = Make(Marines(5, 6), 11);
  EXPECT_NE(Rollout(*a2, 5, 300), Rollout(*c, 5, 300));
}

TEST(SmaxDeterminism, CloneContinuesIdentically) {
  auto a = Make(Marines(4, 4), 2);
  Rollout(*a, 1, 17);
  std::unique_ptr<Env> b = a->Clone();
  EXPECT_EQ(Rollout(*a, 3, 100), Rollout(static_cast<SmaxEnv&>(*b), 3, 100));
}

TEST(SmaxJson, RoundTripIsExactAndContinuesIdentically) {
  for (const bool head : {false, true}) {
    SmaxConfig c = Marines(5, 6);
    c.head_semantics = head;
    auto a = Make(c, 4);
    Rollout(*a, 2, 23);
    const nlohmann::json j = a->ToJson();
    auto b = Make(Marines(3, 3), 9);  // different config: FromJson replaces it
    ASSERT_THAT(b->FromJson(j), IsOk());
    EXPECT_EQ(b->ToJson(), j);
    EXPECT_EQ(b->spec().obs_dim, a->spec().obs_dim);
    // Survives text serialisation too.
    auto d = Make(Marines(3, 3), 9);
    ASSERT_THAT(d->FromJson(nlohmann::json::parse(j.dump())), IsOk());
    EXPECT_EQ(d->ToJson(), j);
    EXPECT_EQ(Rollout(*a, 8, 150), Rollout(*b, 8, 150));
  }
}

TEST(SmaxJson, BadInputNamesFieldAndExpectedValue) {
  auto env = Make(Marines(3, 3));
  const nlohmann::json good = env->ToJson();
  struct Case {
    std::string what;
    std::function<void(nlohmann::json&)> edit;
    std::vector<std::string> message;
  };
  const std::vector<Case> cases = {
      {"family",
       [](nlohmann::json& j) { j["family"] = "lbf"; },
       {"'family'", "\"smax\""}},
      {"num_allies",
       [](nlohmann::json& j) { j["config"]["num_allies"] = 0; },
       {"'config.num_allies'", "integer in [1, 64]"}},
      {"attack_mode",
       [](nlohmann::json& j) { j["config"]["attack_mode"] = "weakest"; },
       {"'config.attack_mode'", "\"closest\" or \"random\""}},
      {"unit count",
       [](nlohmann::json& j) { j["state"]["units"].erase(0); },
       {"'state.units'", "array of 6 units"}},
      {"health",
       [](nlohmann::json& j) { j["state"]["units"][2]["health"] = 50; },
       {"'state.units[2].health'", "number in [0, 45]"}},
      {"pos",
       [](nlohmann::json& j) { j["state"]["units"][1]["pos"] = {1}; },
       {"'state.units[1].pos'", "array of 2 numbers"}},
      {"missing pos",
       [](nlohmann::json& j) { j["state"]["units"][1].erase("pos"); },
       {"'state.units[1].pos'", "missing"}},
      {"alive",
       [](nlohmann::json& j) { j["state"]["units"][4]["alive"] = false; },
       {"'state.units[4].alive'", "expected true"}},
      {"prev_attack",
       [](nlohmann::json& j) { j["state"]["units"][0]["prev_attack"] = 3; },
       {"'state.units[0].prev_attack'", "0 or integer in [5, 7]"}},
      {"unknown",
       [](nlohmann::json& j) { j["state"]["units"][0]["hp"] = 3; },
       {"'state.units[0].hp'", "known fields"}},
      {"name",
       [](nlohmann::json& j) { j["state"]["units"][3]["name"] = "ally_3"; },
       {"'state.units[3].name'", "\"enemy_0\""}},
      {"last_attacked",
       [](nlohmann::json& j) {
         j["state"]["heuristic"][1]["last_attacked"] = 3;
       },
       {"'state.heuristic[1].last_attacked'", "integer in [-1, 2]"}},
      {"rng",
       [](nlohmann::json& j) { j["state"]["rng"] = "nope"; },
       {"'state.rng'"}},
      {"step type",
       [](nlohmann::json& j) { j["state"]["step"] = "x"; },
       {"'state.step'", "integer in"}},
  };
  for (const Case& c : cases) {
    nlohmann::json bad = good;
    c.edit(bad);
    const absl::Status s = env->FromJson(bad);
    EXPECT_THAT(s, StatusIs(absl::StatusCode::kInvalidArgument)) << c.what;
    for (const std::string& m : c.message) {
      EXPECT_THAT(std::string(s.message()), HasSubstr(m)) << c.what;
    }
    EXPECT_EQ(env->ToJson(), good) << c.what << ": env changed on error";
  }
  EXPECT_THAT(env->FromJson(nlohmann::json::array()),
              StatusIs(absl::StatusCode::kInvalidArgument));
}

TEST(SmaxJson, HandWrittenMinimalScenario) {
  auto env = Make(Marines(3, 3));
  const nlohmann::json j = nlohmann::json::parse(R"({
    "family": "smax",
    "config": {"num_allies": 1, "num_enemies": 1},
    "state": {"units": [{"pos": [10, 16], "health": 45}, {"pos": [13, 16], "health": 9}]}
  })");
  ASSERT_THAT(env->FromJson(j), IsOk());
  EXPECT_EQ(env->num_units(), 2);
  std::vector<float> rewards(1);
  StepResult r;
  env->Step({5}, absl::MakeSpan(rewards), &r);  // heuristic enemy shoots back
  EXPECT_TRUE(r.terminated);
  EXPECT_TRUE(env->episode_info().won);
  EXPECT_FLOAT_EQ(env->health(0), 36.f);
}

TEST(SmaxJson, DocumentedExampleLoads) {
  // ctest sets MTMARL_SOURCE_DIR; when run by hand, fall back to this file's
  // location (<root>/envs/smax/smax_env_test.cc).
  std::string root;
  if (const char* env_root = std::getenv("MTMARL_SOURCE_DIR")) {
    root = env_root;
  } else {
    root = __FILE__;
    root = root.substr(0, root.rfind("/envs/smax/"));
  }
  std::ifstream f(root + "/docs/scenario-json-smax.md");
  ASSERT_TRUE(f.good()) << "docs/scenario-json-smax.md not found under "
                        << root;
  std::stringstream text;
  text << f.rdbuf();
  const std::string md = text.str();
  const size_t a = md.find("```json\n");
  ASSERT_NE(a, std::string::npos);
  const size_t b = md.find("```", a + 8);
  auto env = Make(Marines(3, 3));
  ASSERT_THAT(env->FromJson(nlohmann::json::parse(md.substr(a + 8, b - a - 8))),
              IsOk());
  EXPECT_EQ(env->num_allies(), 2);
  EXPECT_EQ(env->step_count(), 12);
  EXPECT_EQ(env->enemy_sticky_target(0), 1);
}

TEST(SmaxRender, ShowsUnits) {
  auto env = Make(Marines(3, 3));
  const std::string s = env->Render();
  EXPECT_THAT(s, HasSubstr("smax 3v3 step 0/100"));
  EXPECT_THAT(s, HasSubstr("ally_2"));
  EXPECT_THAT(s, HasSubstr("enemy_0"));
}

TEST(SmaxPerformance, NoHeapAllocationPerStep) {
  auto env = Make(Marines(10, 11), 5);
  const int n = 10, a = env->spec().num_actions;
  std::vector<int32_t> act(n, kStop);
  std::vector<float> rewards(n), obs(n * env->spec().obs_dim),
      ws(env->world_state_dim());
  std::vector<uint8_t> mask(n * a);
  Rng rng(1, 2);
  alloc_test::AllocationCounter counter;
  for (int t = 0; t < 2000; ++t) {
    env->WriteActionMasks(absl::MakeSpan(mask));
    for (int i = 0; i < n; ++i) {
      int k;
      do {
        k = static_cast<int>(rng.Below(a));
      } while (!mask[i * a + k]);
      act[i] = k;
    }
    StepResult r;
    env->Step(act, absl::MakeSpan(rewards), &r);
    env->WriteObservations(absl::MakeSpan(obs));
    env->WriteWorldState(absl::MakeSpan(ws));
    if (r.terminated || r.truncated) env->Reset();
  }
  EXPECT_EQ(counter.count(), 0);
}

}  // namespace
}  // namespace mtmarl::envs
