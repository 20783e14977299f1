// mtenv: command-line access to every registered environment task.
//
//   mtenv list [--env E] [--split train|test] [--format table|json]
//   mtenv describe TASK
//   mtenv reset TASK --seed S [--instance I] [--step0]
//   mtenv reset SCENARIO.json
//   mtenv step SCENARIO.json --actions "a0,a1,...;a0,a1,..." [--unmasked]
//       [--enemy-actions "e0,h,...;..."]
//   mtenv rollout TASK --policy expert|random|quality=Q --episodes N
//       --seed S [--threads K]
//   mtenv render SCENARIO.json
//   mtenv render TASK --policy P --seed S [--gif out.gif] [--max-steps M]
//   mtenv expert-table [--episodes 320] [--env E] [--seed S] [--threads K]
//
// Errors (unknown task, unknown field, malformed JSON, illegal action, bad
// flags) print one line "mtenv: error: ..." on stderr and exit with status 2.
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/ascii.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"
#include "common/file_util.h"
#include "common/progress.h"
#include "common/provenance.h"
#include "common/rng.h"
#include "common/status_macros.h"
#include "envs/cli/gif_writer.h"
#include "envs/core/canvas.h"
#include "envs/core/json_util.h"
#include "envs/registry/registry.h"
#include "envs/registry/scenario_env.h"

namespace mtmarl::envs {
namespace {

using nlohmann::json;

constexpr int kUsageError = 2;

// ------------------------------------------------------------- helpers

json SpecJson(const EnvSpec& spec) {
  json blocks = json::array();
  for (const ObsBlock& b : spec.blocks) {
    blocks.push_back({{"name", b.name},
                      {"count", b.count},
                      {"width", b.width},
                      {"pad", b.pad}});
  }
  return {{"family", spec.family},         {"num_agents", spec.num_agents},
          {"obs_dim", spec.obs_dim},       {"num_actions", spec.num_actions},
          {"time_limit", spec.time_limit}, {"blocks", blocks}};
}

json TaskJson(const Task& t) {
  json descriptor = json::object();
  for (const auto& [k, v] : t.descriptor) descriptor[k] = v;
  return {{"name", t.name},
          {"family", t.family},
          {"scenario", t.scenario},
          {"split", SplitName(t.split)},
          {"config", t.config},
          {"spec", SpecJson(t.spec)},
          {"descriptor", descriptor},
          {"value_support", {t.value_min, t.value_max}}};
}

absl::StatusOr<json> ReadJsonFile(const std::string& path) {
  std::string text;
  if (path == "-") {
    std::stringstream ss;
    ss << std::cin.rdbuf();
    text = ss.str();
  } else {
    auto content = ReadFile(path);
    if (!content.ok()) {
      return absl::NotFoundError(
          absl::StrCat("cannot read scenario file '", path,
                       "': ", content.status().message()));
    }
    text = *std::move(content);
  }
  return json_util::Parse(text, absl::StrCat("'", path, "'"));
}

// Builds an env holding the scenario with its family's own reader, so any
// config the family accepts works (docs/scenario-json.md). A "task" field,
// when present, must name a registered task of the scenario's family.
absl::StatusOr<std::unique_ptr<Env>> EnvFromScenario(const json& scenario) {
  if (!scenario.is_object()) {
    return absl::InvalidArgumentError("scenario: expected a JSON object");
  }
  std::string family, task_name;
  RETURN_IF_ERROR(json_util::GetString(scenario, "", "family", &family));
  RETURN_IF_ERROR(json_util::OptString(scenario, "", "task", &task_name));
  if (!task_name.empty()) {
    ASSIGN_OR_RETURN(const Task* t, FindTask(task_name));
    if (t->family != family) {
      return absl::InvalidArgumentError(
          absl::StrCat("field 'task': task ", task_name, " is not of family '",
                       family, "'"));
    }
  }
  return CreateEnvFromScenario(scenario);
}

std::string MaskString(const uint8_t* m, int n) {
  std::vector<int> v(m, m + n);
  return absl::StrJoin(v, ",");
}

// Marks a heuristic enemy action in --enemy-actions ("h").
constexpr int32_t kHeuristic = kHeuristicEnemyAction;

// Parses "a0,a1;a0,a1" into steps of actions (`flag` names the option and
// `who` the units in messages; `allow_h` accepts "h" as kHeuristic).
absl::StatusOr<std::vector<std::vector<int32_t>>> ParseActions(
    const std::string& text, int num_agents, const char* flag = "--actions",
    const char* who = "agents", bool allow_h = false) {
  std::vector<std::vector<int32_t>> steps;
  int k = 0;
  for (absl::string_view group :
       absl::StrSplit(text, ';', absl::SkipWhitespace())) {
    ++k;
    std::vector<int32_t> actions;
    for (absl::string_view tok : absl::StrSplit(group, ',')) {
      int32_t a = 0;
      if (allow_h && absl::StripAsciiWhitespace(tok) == "h") {
        a = kHeuristic;
      } else if (!absl::SimpleAtoi(tok, &a)) {
        return absl::InvalidArgumentError(absl::StrCat(
            flag, ": step ", k, ": '", std::string(tok), "' is not an integer ",
            allow_h ? "action or 'h'" : "action"));
      }
      actions.push_back(a);
    }
    if (static_cast<int>(actions.size()) != num_agents) {
      return absl::InvalidArgumentError(
          absl::StrCat(flag, ": step ", k, " has ", actions.size(),
                       " actions, the scenario has ", num_agents, " ", who));
    }
    steps.push_back(std::move(actions));
  }
  if (steps.empty()) {
    return absl::InvalidArgumentError(absl::StrCat(
        flag, ": no steps given (expected \"a0,a1,...;a0,a1,...\")"));
  }
  return steps;
}

struct EpisodeStats {
  double ret = 0.0;
  int length = 0;
  EpisodeInfo info;
};

// Runs one episode of `task` (env instance `episode`, policy Rng (seed,
// episode)), so results do not depend on how episodes are spread on threads.
EpisodeStats RunEpisode(const Task& task, Policy& policy, uint64_t seed,
                        uint64_t episode, std::vector<Canvas>* frames,
                        std::string* ascii, int max_steps) {
  std::unique_ptr<Env> env = task.make_env(seed, episode);
  Rng rng(seed, episode + (uint64_t{1} << 40));
  const int n = env->spec().num_agents;
  std::vector<int32_t> actions(n);
  std::vector<float> rewards(n);
  policy.Reset(*env);
  EpisodeStats stats;
  auto snapshot = [&]() {
    if (frames != nullptr) {
      Canvas c;
      if (!env->DrawFrame(&c)) DrawTextFrame(env->Render(), 10, &c);
      frames->push_back(std::move(c));
    }
    if (ascii != nullptr) absl::StrAppend(ascii, env->Render(), "\n");
  };
  snapshot();
  StepResult r;
  do {
    policy.Act(*env, rng, absl::MakeSpan(actions));
    env->Step(actions, absl::MakeSpan(rewards), &r);
    stats.ret += r.team_reward;
    ++stats.length;
    snapshot();
  } while (!r.terminated && !r.truncated &&
           (max_steps <= 0 || stats.length < max_steps));
  stats.info = env->episode_info();
  return stats;
}

struct Summary {
  double mean = 0, std = 0, min = 0, max = 0;
};

Summary Summarise(const std::vector<double>& v) {
  Summary s;
  if (v.empty()) return s;
  s.min = *std::min_element(v.begin(), v.end());
  s.max = *std::max_element(v.begin(), v.end());
  for (double x : v) s.mean += x;
  s.mean /= v.size();
  for (double x : v) s.std += (x - s.mean) * (x - s.mean);
  s.std = v.size() > 1 ? std::sqrt(s.std / (v.size() - 1)) : 0.0;
  return s;
}

// Runs `episodes` episodes on `threads` threads; each thread owns a policy.
absl::StatusOr<std::vector<EpisodeStats>> RunEpisodes(
    const Task& task, const std::string& policy_spec, int episodes,
    uint64_t seed, int threads, Progress* progress) {
  std::vector<std::unique_ptr<Policy>> policies;
  for (int k = 0; k < threads; ++k) {
    ASSIGN_OR_RETURN(std::unique_ptr<Policy> p,
                     MakePolicyFromSpec(task, policy_spec));
    policies.push_back(std::move(p));
  }
  std::vector<EpisodeStats> stats(episodes);
  auto work = [&](int k) {
    for (int e = k; e < episodes; e += threads) {
      stats[e] = RunEpisode(task, *policies[k], seed, e, nullptr, nullptr, 0);
      if (progress != nullptr) progress->Add(1);
    }
  };
  std::vector<std::thread> pool;
  for (int k = 1; k < threads; ++k) pool.emplace_back(work, k);
  work(0);
  for (std::thread& t : pool) t.join();
  return stats;
}

bool IsFile(const std::string& path) {
  std::ifstream f(path);
  return f.good();
}

// ------------------------------------------------------------ commands

absl::Status CmdList(const std::string& env_filter,
                     const std::string& split_filter,
                     const std::string& format) {
  if (!env_filter.empty() && std::find(Families().begin(), Families().end(),
                                       env_filter) == Families().end()) {
    return absl::InvalidArgumentError(
        absl::StrCat("--env: unknown family '", env_filter,
                     "' (known: ", absl::StrJoin(Families(), ", "), ")"));
  }
  std::vector<const Task*> tasks;
  for (const Task& t : AllTasks()) {
    if (!env_filter.empty() && t.family != env_filter) continue;
    if (!split_filter.empty() && split_filter != SplitName(t.split)) continue;
    tasks.push_back(&t);
  }
  if (format == "json") {
    json out = json::array();
    for (const Task* t : tasks) out.push_back(TaskJson(*t));
    std::cout << out.dump() << "\n";
    return absl::OkStatus();
  }
  std::cout << absl::StrFormat("%-28s %-5s %6s %7s %7s %6s  %s\n", "task",
                               "split", "agents", "obs_dim", "actions", "limit",
                               "descriptor");
  for (const Task* t : tasks) {
    std::vector<std::string> d;
    for (const auto& [k, v] : t->descriptor)
      d.push_back(absl::StrCat(k, "=", v));
    std::cout << absl::StrFormat("%-28s %-5s %6d %7d %7d %6d  %s\n", t->name,
                                 SplitName(t->split), t->spec.num_agents,
                                 t->spec.obs_dim, t->spec.num_actions,
                                 t->spec.time_limit, absl::StrJoin(d, " "));
  }
  std::cout << tasks.size() << " tasks\n";
  return absl::OkStatus();
}

absl::Status CmdDescribe(const std::string& name) {
  ASSIGN_OR_RETURN(const Task* t, FindTask(name));
  std::cout << TaskJson(*t).dump(2) << "\n";
  return absl::OkStatus();
}

// Rows [n, width] of a flat buffer as a JSON array of arrays.
template <typename T>
json Rows(const std::vector<T>& flat, int n, int width) {
  json rows = json::array();
  for (int i = 0; i < n; ++i) {
    rows.push_back(
        std::vector<T>(flat.begin() + static_cast<size_t>(i) * width,
                       flat.begin() + static_cast<size_t>(i + 1) * width));
  }
  return rows;
}

// The part of an output line every step and the step-0 line share: the
// state, observations, masks and, for SMAX, the enemies' observations.
json StateLine(const Env& env) {
  const EnvSpec& spec = env.spec();
  const int n = spec.num_agents;
  std::vector<float> obs(static_cast<size_t>(n) * spec.obs_dim);
  std::vector<uint8_t> masks(static_cast<size_t>(n) * spec.num_actions);
  env.WriteObservations(absl::MakeSpan(obs));
  env.WriteActionMasks(absl::MakeSpan(masks));
  std::vector<int> mask_ints(masks.begin(), masks.end());
  json line = {{"step", env.step_count()},
               {"scenario", env.ToJson()},
               {"observations", Rows(obs, n, spec.obs_dim)},
               {"masks", Rows(mask_ints, n, spec.num_actions)}};
  if (const int m = NumEnemies(env); m > 0) {
    // Enemy e's own view (unit N + e; it sees the units in reverse order).
    const int width = EnemyObservationDim(env);
    std::vector<float> enemy(static_cast<size_t>(m) * width);
    WriteEnemyObservations(env, absl::MakeSpan(enemy));
    line["enemy_observations"] = Rows(enemy, m, width);
  }
  return line;
}

// dm_env-style step type of an output line: "first" (step 0 of a replay),
// "mid", or "last" (terminated or truncated).
const char* StepType(const StepResult& r) {
  return (r.terminated || r.truncated) ? "last" : "mid";
}

absl::Status CmdReset(const std::string& target, bool has_seed, uint64_t seed,
                      uint64_t instance, bool step0) {
  std::unique_ptr<Env> env;
  if (IsFile(target) || target == "-") {
    // A scenario: printed as it stands (no Reset()), as the step-0 line.
    ASSIGN_OR_RETURN(json scenario, ReadJsonFile(target));
    ASSIGN_OR_RETURN(env, EnvFromScenario(scenario));
    step0 = true;
  } else {
    absl::StatusOr<const Task*> t = FindTask(target);
    if (!t.ok()) {
      return absl::NotFoundError(absl::StrCat(
          "'", target, "' is neither a readable scenario file nor a task: ",
          t.status().message()));
    }
    if (!has_seed) {
      return absl::InvalidArgumentError(
          "--seed is required when resetting a task");
    }
    env = (*t)->make_env(seed, instance);
    if (!step0) {
      std::cout << env->ToJson().dump() << "\n";
      return absl::OkStatus();
    }
  }
  json line = StateLine(*env);
  line["step_type"] = "first";
  line["discounts"] = std::vector<float>(env->spec().num_agents, 1.f);
  std::cout << line.dump() << "\n";
  return absl::OkStatus();
}

struct StepFlags {
  std::string actions;
  bool unmasked = false;
  std::string enemy_actions;  // SMAX only; "" = the heuristic
};

absl::Status CmdStep(const std::string& path, const StepFlags& flags) {
  ASSIGN_OR_RETURN(json scenario, ReadJsonFile(path));
  ASSIGN_OR_RETURN(std::unique_ptr<Env> env, EnvFromScenario(scenario));
  const EnvSpec& spec = env->spec();
  ASSIGN_OR_RETURN(auto steps, ParseActions(flags.actions, spec.num_agents));
  const int num_enemies = NumEnemies(*env);
  std::vector<std::vector<int32_t>> enemy_steps;
  if (!flags.enemy_actions.empty()) {
    if (num_enemies == 0) {
      return absl::InvalidArgumentError(absl::StrCat(
          "--enemy-actions: only SMAX scenarios have enemies (this "
          "one is ",
          spec.family, ")"));
    }
    ASSIGN_OR_RETURN(enemy_steps,
                     ParseActions(flags.enemy_actions, num_enemies,
                                  "--enemy-actions", "enemies", true));
    if (enemy_steps.size() != steps.size()) {
      return absl::InvalidArgumentError(
          absl::StrCat("--enemy-actions: ", enemy_steps.size(),
                       " steps given, --actions has ", steps.size()));
    }
  }
  const int n = spec.num_agents, a_count = spec.num_actions;
  std::vector<float> rewards(n), discounts(n);
  std::vector<uint8_t> masks(static_cast<size_t>(n) * a_count);
  std::string out;  // printed only if every step is valid (no partial output)
  for (size_t k = 0; k < steps.size(); ++k) {
    env->WriteActionMasks(absl::MakeSpan(masks));
    for (int i = 0; i < n; ++i) {
      const int32_t a = steps[k][i];
      const uint8_t* m = &masks[static_cast<size_t>(i) * a_count];
      if (flags.unmasked && (a < 0 || a >= a_count)) {
        return absl::InvalidArgumentError(
            absl::StrCat("step ", k + 1, ": action ", a, " of agent ", i,
                         " is out of range [0, ", a_count - 1, "]"));
      }
      if (!flags.unmasked && (a < 0 || a >= a_count || !m[a])) {
        std::vector<int> legal;
        for (int b = 0; b < a_count; ++b) {
          if (m[b]) legal.push_back(b);
        }
        return absl::InvalidArgumentError(absl::StrCat(
            "step ", k + 1, ": action ", a, " of agent ", i,
            " is illegal (mask ", MaskString(m, a_count), "; legal actions ",
            absl::StrJoin(legal, ","), "; --unmasked applies it anyway)"));
      }
    }
    StepResult r;
    json enemy_used;
    if (num_enemies > 0) {
      // The heuristic's choice for enemies not given (all by default); see
      // StepWithEnemyActions (envs/registry/scenario_env.h).
      const int m = num_enemies, e_count = NumEnemyActions(*env);
      std::vector<int32_t> enemy(m, kHeuristic);
      if (!enemy_steps.empty()) enemy = enemy_steps[k];
      for (int e = 0; e < m; ++e) {
        if (enemy[e] != kHeuristic && (enemy[e] < 0 || enemy[e] >= e_count)) {
          return absl::InvalidArgumentError(absl::StrCat(
              "--enemy-actions: step ", k + 1, ": action ", enemy[e],
              " of enemy ", e, " is out of range [0, ", e_count - 1,
              "] (0-3 move, 4 stop, 5+k attack ally N-1-k) or 'h'"));
        }
      }
      StepWithEnemyActions(*env, steps[k], absl::MakeSpan(enemy),
                           absl::MakeSpan(rewards), &r);
      // An 'h' left unresolved means the episode was already over (nothing
      // was applied): printed as null.
      if (std::count(enemy.begin(), enemy.end(), kHeuristic) == 0)
        enemy_used = enemy;
    } else {
      env->Step(steps[k], absl::MakeSpan(rewards), &r);
    }
    WriteUpstreamDiscounts(*env, absl::MakeSpan(discounts));
    json line = StateLine(*env);
    line["rewards"] = rewards;
    line["team_reward"] = r.team_reward;
    line["terminated"] = r.terminated;
    line["truncated"] = r.truncated;
    line["step_type"] = StepType(r);
    line["discounts"] = discounts;
    if (num_enemies > 0) line["enemy_actions"] = enemy_used;
    absl::StrAppend(&out, line.dump(), "\n");
  }
  std::cout << out;
  return absl::OkStatus();
}

absl::Status CmdRollout(const std::string& name, const std::string& policy,
                        int episodes, uint64_t seed, int threads,
                        const std::string& format) {
  ASSIGN_OR_RETURN(const Task* t, FindTask(name));
  if (episodes < 1)
    return absl::InvalidArgumentError("--episodes must be >= 1");
  if (threads < 1) return absl::InvalidArgumentError("--threads must be >= 1");
  threads = std::min(threads, episodes);
  Progress progress(absl::StrCat("rollout ", t->name), episodes, "episodes",
                    isatty(STDERR_FILENO) != 0);
  ASSIGN_OR_RETURN(auto stats,
                   RunEpisodes(*t, policy, episodes, seed, threads, &progress));
  progress.Finish();
  std::vector<double> rets, lens, eaten, deliveries, connections, wins;
  for (const EpisodeStats& s : stats) {
    rets.push_back(s.ret);
    lens.push_back(s.length);
    eaten.push_back(s.info.percent_eaten);
    deliveries.push_back(s.info.deliveries);
    connections.push_back(s.info.connections);
    wins.push_back(s.info.won ? 1.0 : 0.0);
  }
  const Summary r = Summarise(rets), l = Summarise(lens);
  json info = {{"percent_eaten", Summarise(eaten).mean},
               {"deliveries", Summarise(deliveries).mean},
               {"connections", Summarise(connections).mean},
               {"win_rate", Summarise(wins).mean}};
  if (format == "json") {
    std::cout << json{{"task", t->name},
                      {"policy", policy},
                      {"episodes", episodes},
                      {"seed", seed},
                      {"return",
                       {{"mean", r.mean},
                        {"std", r.std},
                        {"min", r.min},
                        {"max", r.max}}},
                      {"length",
                       {{"mean", l.mean},
                        {"std", l.std},
                        {"min", l.min},
                        {"max", l.max}}},
                      {"episode_info_mean", info}}
                     .dump()
              << "\n";
    return absl::OkStatus();
  }
  std::cout << absl::StrFormat("task %s  policy %s  episodes %d  seed %d\n",
                               t->name, policy, episodes, seed);
  std::cout << absl::StrFormat("%-8s %10s %10s %10s %10s\n", "", "mean", "std",
                               "min", "max");
  std::cout << absl::StrFormat("%-8s %10.4f %10.4f %10.4f %10.4f\n", "return",
                               r.mean, r.std, r.min, r.max);
  std::cout << absl::StrFormat("%-8s %10.2f %10.2f %10.0f %10.0f\n", "length",
                               l.mean, l.std, l.min, l.max);
  std::cout << "episode info (means): " << info.dump() << "\n";
  return absl::OkStatus();
}

absl::Status CmdRender(const std::string& target, const std::string& policy,
                       uint64_t seed, const std::string& gif, int max_steps,
                       int delay_cs) {
  if (IsFile(target) || target == "-") {
    ASSIGN_OR_RETURN(json scenario, ReadJsonFile(target));
    ASSIGN_OR_RETURN(std::unique_ptr<Env> env, EnvFromScenario(scenario));
    if (!gif.empty()) {
      Canvas c;
      if (!env->DrawFrame(&c)) DrawTextFrame(env->Render(), 10, &c);
      RETURN_IF_ERROR(WriteGif(gif, {c}, delay_cs));
      std::cout << "wrote " << gif << " (1 frame)\n";
      return absl::OkStatus();
    }
    std::cout << env->Render();
    return absl::OkStatus();
  }
  absl::StatusOr<const Task*> t = FindTask(target);
  if (!t.ok()) {
    return absl::NotFoundError(absl::StrCat(
        "'", target, "' is neither a readable scenario file nor a task: ",
        t.status().message()));
  }
  ASSIGN_OR_RETURN(std::unique_ptr<Policy> p, MakePolicyFromSpec(**t, policy));
  std::vector<Canvas> frames;
  std::string ascii;
  EpisodeStats s = RunEpisode(**t, *p, seed, 0, gif.empty() ? nullptr : &frames,
                              gif.empty() ? &ascii : nullptr, max_steps);
  if (!gif.empty()) {
    RETURN_IF_ERROR(WriteGif(gif, frames, delay_cs));
    std::cout << absl::StrFormat(
        "wrote %s (%d frames, return %.4f, length %d)\n", gif,
        static_cast<int>(frames.size()), s.ret, s.length);
  } else {
    std::cout << ascii
              << absl::StrFormat("return %.4f, length %d\n", s.ret, s.length);
  }
  return absl::OkStatus();
}

// Rough expert-return targets, inferred from the reference environments (not
// measured; docs/envs.md, 'Expert returns'), for the expert table's "rough
// target" column; "-" where there is none.
std::string SpecEstimate(const Task& t) {
  const std::string& f = t.family;
  const std::string& sc = t.scenario;
  if (f == "lbf") return "0.95–1.0";
  if (f == "rware") {
    if (sc == "tiny-2ag" || sc == "small-2ag") return "20–30";
    if (sc == "tiny-4ag") return "35–50";
    if (sc == "medium-2ag") return "15–25";
    if (sc == "xlarge-8ag") return "25–40";
    return "-";
  }
  if (f == "connector") {
    const int g = std::atoi(sc.c_str());
    if (g == 12) return "0.75–0.85";
    if (g >= 30 && g <= 39) return "0.4–0.7";
    if (g >= 60) return "0.0–0.5";
    return "-";
  }
  if (f == "smax") {
    if (sc == "10m_vs_12m" || sc == "13m_vs_15m") return "1.0–1.5 (win 15–50%)";
    if (sc.find("_vs_") != std::string::npos) return "1.3–1.8 (win 40–80%)";
    return "1.8–2.0 (win 85–100%)";
  }
  return "-";
}

// The family's own success measure of a set of episodes, e.g. "win 91.2%".
std::string EpisodeInfoSummary(const Task& t,
                               const std::vector<EpisodeStats>& stats) {
  double sum = 0.0;
  for (const EpisodeStats& s : stats) {
    if (t.family == "lbf") sum += s.info.percent_eaten;
    if (t.family == "rware") sum += s.info.deliveries;
    if (t.family == "connector")
      sum += static_cast<double>(s.info.connections) / t.spec.num_agents;
    if (t.family == "smax") sum += s.info.won ? 1.0 : 0.0;
  }
  const double mean = stats.empty() ? 0.0 : sum / stats.size();
  if (t.family == "lbf") return absl::StrFormat("eaten %.1f%%", mean);
  if (t.family == "rware") return absl::StrFormat("deliveries %.1f", mean);
  if (t.family == "connector")
    return absl::StrFormat("connected %.1f%%", 100.0 * mean);
  if (t.family == "smax") return absl::StrFormat("win %.1f%%", 100.0 * mean);
  return "-";
}

// One Markdown table over every (or one family's) registered task: expert
// and random returns over `episodes` episodes each (episode e: env instance
// e, policy Rng (seed, e + 2^40); see RunEpisodes), the family's success
// measure, and the rough target. Results do not depend on --threads.
absl::Status CmdExpertTable(int episodes, const std::string& env_filter,
                            uint64_t seed, int threads) {
  if (episodes < 1)
    return absl::InvalidArgumentError("--episodes must be >= 1");
  if (threads < 1) return absl::InvalidArgumentError("--threads must be >= 1");
  std::vector<const Task*> tasks;
  for (const Task& t : AllTasks()) {
    if (env_filter.empty() || t.family == env_filter) tasks.push_back(&t);
  }
  if (tasks.empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat("--env: no tasks for '", env_filter, "' (expected one of ",
                     absl::StrJoin(Families(), ", "), ")"));
  }
  const auto start = std::chrono::steady_clock::now();
  Progress progress("expert-table",
                    static_cast<int64_t>(tasks.size()) * episodes * 2,
                    "episodes", isatty(STDERR_FILENO) != 0);
  std::string out = absl::StrFormat(
      "Expert and random returns, %d episodes per task and policy, seed %d "
      "(`mtenv expert-table --episodes %d --seed %d%s`).\n\n",
      episodes, seed, episodes, seed,
      env_filter.empty() ? "" : absl::StrCat(" --env ", env_filter));
  absl::StrAppend(&out,
                  "| task | split | agents | expert return (mean ± std) | "
                  "expert length | expert success | random return (mean ± "
                  "std) | random success | rough target |\n");
  absl::StrAppend(&out, "|---|---|---|---|---|---|---|---|---|\n");
  for (const Task* t : tasks) {
    const int k = std::min(threads, episodes);
    ASSIGN_OR_RETURN(auto e,
                     RunEpisodes(*t, "expert", episodes, seed, k, &progress));
    ASSIGN_OR_RETURN(auto r,
                     RunEpisodes(*t, "random", episodes, seed, k, &progress));
    std::vector<double> er, rr, el;
    for (const auto& s : e) {
      er.push_back(s.ret);
      el.push_back(s.length);
    }
    for (const auto& s : r) rr.push_back(s.ret);
    const Summary es = Summarise(er), rs = Summarise(rr), ls = Summarise(el);
    absl::StrAppendFormat(
        &out,
        "| %s | %s | %d | %.3f ± %.3f | %.1f | %s | %.3f ± %.3f | %s | %s |\n",
        t->name, SplitName(t->split), t->spec.num_agents, es.mean, es.std,
        ls.mean, EpisodeInfoSummary(*t, e), rs.mean, rs.std,
        EpisodeInfoSummary(*t, r), SpecEstimate(*t));
  }
  progress.Finish();
  const double secs =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start)
          .count();
  std::cerr << absl::StrFormat(
      "expert-table: %d tasks, %.0f s wall on %d "
      "thread(s)\n",
      static_cast<int>(tasks.size()), secs, threads);
  std::cout << out;
  return absl::OkStatus();
}

int Fail(const absl::Status& status) {
  std::string msg(status.message());
  std::replace(msg.begin(), msg.end(), '\n', ' ');
  std::cerr << "mtenv: error: " << msg << "\n";
  return kUsageError;
}

int Main(int argc, char** argv) {
  CLI::App app{
      "mtenv: inspect, step, roll out and render the paper's environment "
      "tasks"};
  app.set_version_flag("--version",
                       [] { return mtmarl::VersionText("mtenv"); });
  app.require_subcommand(1);
  app.set_help_all_flag("--help-all", "Help for every subcommand");

  std::string env_filter, split_filter, format = "table";
  auto* list = app.add_subcommand("list", "List registered tasks");
  list->add_option("--env", env_filter,
                   "Only this family (lbf, rware, connector, smax)");
  list->add_option("--split", split_filter, "Only this split")
      ->check(CLI::IsMember({"train", "test"}));
  list->add_option("--format", format, "table or json")
      ->check(CLI::IsMember({"table", "json"}));

  std::string task_name;
  auto* describe = app.add_subcommand(
      "describe", "Print a task's config, spec and descriptor");
  describe->add_option("task", task_name, "Task name, e.g. lbf/8x8-2p-2f")
      ->required();

  uint64_t seed = 0, instance = 0;
  bool step0 = false;
  auto* reset = app.add_subcommand(
      "reset",
      "Print the scenario JSON of a fresh episode of a task, or the step-0 "
      "line (observations, masks, discounts, state) of a scenario file");
  reset
      ->add_option("task", task_name,
                   "Task name, or a scenario JSON file ('-' = stdin)")
      ->required();
  auto* reset_seed =
      reset->add_option("--seed", seed, "Env seed (required for a task)");
  reset->add_option("--instance", instance, "Env instance (RNG stream)");
  reset->add_flag("--step0", step0,
                  "For a task: print the step-0 line instead of the scenario "
                  "(a scenario file always prints it)");

  std::string scenario_path;
  StepFlags step_flags;
  auto* step = app.add_subcommand(
      "step",
      "Step a scenario; one JSON line per step (state, observations, masks, "
      "rewards, discounts, step_type; SMAX: enemy actions and observations)");
  step->add_option("scenario", scenario_path,
                   "Scenario JSON file ('-' = stdin)")
      ->required();
  step->add_option("--actions", step_flags.actions,
                   "Actions per step: \"a0,a1,...;a0,a1,...\"")
      ->required();
  step->add_flag("--unmasked", step_flags.unmasked,
                 "Apply actions the mask forbids, with the original env's "
                 "semantics (docs/scenario-json.md, 'Unmasked actions')");
  step->add_option("--enemy-actions", step_flags.enemy_actions,
                   "SMAX: enemy actions per step, \"e0,e1,...;...\" (0-3 "
                   "move, 4 stop, 5+k attack ally N-1-k, h = heuristic); "
                   "default: the heuristic for every enemy");

  std::string policy = "expert";
  int episodes = 10, threads = 1;
  auto* rollout =
      app.add_subcommand("rollout", "Return/length statistics of a policy");
  rollout->add_option("task", task_name, "Task name")->required();
  rollout->add_option("--policy", policy, "expert | random | quality=Q");
  rollout->add_option("--episodes", episodes, "Episodes");
  rollout->add_option("--seed", seed, "Seed (episode e uses env instance e)");
  rollout->add_option("--threads", threads,
                      "Worker threads (results do not depend on it)");
  rollout->add_option("--format", format, "table or json")
      ->check(CLI::IsMember({"table", "json"}));

  std::string target, gif;
  int max_steps = 0, delay_cs = 20;
  auto* render = app.add_subcommand(
      "render", "ASCII render of a scenario, or a GIF of an episode");
  render->add_option("target", target, "Scenario JSON file, or a task name")
      ->required();
  render->add_option("--policy", policy, "Policy for a task episode");
  render->add_option("--seed", seed, "Seed for a task episode");
  render->add_option("--gif", gif, "Write an animated GIF here");
  render->add_option("--max-steps", max_steps,
                     "Stop the episode after this many steps");
  render->add_option("--delay", delay_cs, "GIF frame delay in 1/100 s");

  int table_episodes = 320;
  auto* table = app.add_subcommand(
      "expert-table",
      "Markdown table, one row per task: expert and random return (mean ± "
      "std), length, success (LBF food eaten, RWARE deliveries, Connector "
      "agents connected, SMAX win rate) and a rough target return");
  table->add_option("--episodes", table_episodes,
                    "Episodes per task and policy (default 320)");
  table->add_option("--env", env_filter, "Only this family");
  table->add_option("--seed", seed, "Seed");
  table->add_option("--threads", threads,
                    "Worker threads (default 1; results do not depend on it)");

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    if (e.get_exit_code() == 0) return app.exit(e);  // --help
    std::cerr << "mtenv: error: " << e.what() << " (see mtenv --help)\n";
    return kUsageError;
  }
  absl::Status status;
  try {
    if (*list) status = CmdList(env_filter, split_filter, format);
    if (*describe) status = CmdDescribe(task_name);
    if (*reset)
      status =
          CmdReset(task_name, reset_seed->count() > 0, seed, instance, step0);
    if (*step) status = CmdStep(scenario_path, step_flags);
    if (*rollout)
      status = CmdRollout(task_name, policy, episodes, seed, threads, format);
    if (*render)
      status = CmdRender(target, policy, seed, gif, max_steps, delay_cs);
    if (*table)
      status = CmdExpertTable(table_episodes, env_filter, seed, threads);
  } catch (const std::exception& e) {
    status = absl::InternalError(e.what());
  }
  if (!status.ok()) return Fail(status);
  return 0;
}

}  // namespace
}  // namespace mtmarl::envs

int main(int argc, char** argv) { return mtmarl::envs::Main(argc, argv); }
