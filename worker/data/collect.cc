#include "worker/data/collect.h"

#include <sys/stat.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <memory>
#include <mutex>
#include <thread>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/file_util.h"
#include "common/logging.h"
#include "common/progress.h"
#include "common/provenance.h"
#include "common/rng.h"
#include "common/status_macros.h"
#include "envs/registry/registry.h"

namespace mtmarl::data {
namespace {

constexpr uint64_t kPolicySalt = 0x706f6c6963790000ULL;  // "policy"
constexpr char kPartialMarker[] = ".mtmarl_partial";
constexpr char kStateFile[] = ".collect_state.json";

bool Exists(const std::string& path) {
  struct stat st;
  return ::stat(path.c_str(), &st) == 0;
}

// One episode's recorded steps (native layout). Reused across rollouts, so
// capacity is allocated once.
struct EpisodeBuffer {
  std::vector<float> obs, rewards, team;
  std::vector<int32_t> actions;
  std::vector<uint8_t> legal, term, trunc;
  int64_t steps = 0;
  double ret = 0.0;

  void Clear() {
    obs.clear(), rewards.clear(), team.clear(), actions.clear();
    legal.clear(), term.clear(), trunc.clear();
    steps = 0, ret = 0.0;
  }
};

// Runs one full episode of `env` (re-seeded with (env_seed, instance)) under
// `policy`, recording into `buf` when non-null.
absl::Status RunEpisode(const envs::Task& task, envs::Env& env,
                        envs::Policy& policy, uint64_t env_seed,
                        uint64_t instance, Rng& rng, EpisodeBuffer* buf,
                        double* episode_return) {
  const envs::EnvSpec& spec = env.spec();
  const int n = spec.num_agents, o = spec.obs_dim, a = spec.num_actions;
  std::vector<int32_t> actions(n);
  std::vector<float> rewards(n);
  env.Seed(env_seed, instance);
  env.Reset();
  policy.Reset(env);
  const int64_t cap =
      2 * static_cast<int64_t>(std::max(spec.time_limit, 1)) + 1000;
  double ret = 0.0;
  for (int64_t t = 0;; ++t) {
    if (t >= cap) {
      return absl::InternalError(
          absl::StrCat("task ", task.name, ": episode did not end within ", cap,
                       " steps (time_limit ", spec.time_limit, ")"));
    }
    if (buf != nullptr) {
      const size_t oo = buf->obs.size(), lo = buf->legal.size();
      buf->obs.resize(oo + static_cast<size_t>(n) * o);
      buf->legal.resize(lo + static_cast<size_t>(n) * a);
      env.WriteObservations(absl::MakeSpan(buf->obs.data() + oo, n * o));
      env.WriteActionMasks(absl::MakeSpan(buf->legal.data() + lo, n * a));
    }
    policy.Act(env, rng, absl::MakeSpan(actions));
    envs::StepResult res;
    env.Step(actions, absl::MakeSpan(rewards), &res);
    ret += res.team_reward;
    if (buf != nullptr) {
      buf->actions.insert(buf->actions.end(), actions.begin(), actions.end());
      buf->rewards.insert(buf->rewards.end(), rewards.begin(), rewards.end());
      buf->team.push_back(res.team_reward);
      buf->term.push_back(res.terminated ? 1 : 0);
      buf->trunc.push_back(res.truncated && !res.terminated ? 1 : 0);
      ++buf->steps;
    }
    if (res.terminated || res.truncated) break;
  }
  if (buf != nullptr) buf->ret = ret;
  *episode_return = ret;
  return absl::OkStatus();
}

// Runs fn(worker, i) for i in [0, n) on `threads` threads; returns the error
// of the lowest failing index.
absl::Status ParallelFor(int n, int threads,
                         const std::function<absl::Status(int, int)>& fn) {
  threads = std::max(1, std::min(threads, n));
  std::vector<absl::Status> errors(n);
  std::atomic<int> next{0};
  auto work = [&](int worker) {
    for (int i = next.fetch_add(1); i < n; i = next.fetch_add(1)) {
      errors[i] = fn(worker, i);
    }
  };
  if (threads == 1) {
    work(0);
  } else {
    std::vector<std::thread> pool;
    for (int w = 0; w < threads; ++w) pool.emplace_back(work, w);
    for (std::thread& t : pool) t.join();
  }
  for (const absl::Status& s : errors) RETURN_IF_ERROR(s);
  return absl::OkStatus();
}

struct ReturnStats {
  double mean = 0, std = 0, min = 0, max = 0;
};
ReturnStats Summarise(const std::vector<double>& r) {
  ReturnStats s;
  if (r.empty()) return s;
  s.min = *std::min_element(r.begin(), r.end());
  s.max = *std::max_element(r.begin(), r.end());
  double sum = 0;
  for (double x : r) sum += x;
  s.mean = sum / r.size();
  double var = 0;
  for (double x : r) var += (x - s.mean) * (x - s.mean);
  s.std = std::sqrt(var / r.size());
  return s;
}

nlohmann::json Fingerprint(const CollectConfig& c) {
  nlohmann::json f = {{"format_version", kDatasetFormatVersion},
                      {"task", c.task},
                      {"seed", c.seed},
                      {"rollouts", c.rollouts},
                      {"episodes_per_rollout", c.episodes_per_rollout},
                      {"quality_exponent", c.quality_exponent},
                      {"reference_episodes", c.reference_episodes},
                      {"compressor", CompressorName(c.compressor)},
                      {"compression_level", c.compression_level},
                      {"chunk_target_bytes", c.chunk_target_bytes}};
  // Only when set, so collections without a budget keep their fingerprint.
  if (c.steps_per_rollout > 0) f["steps_per_rollout"] = c.steps_per_rollout;
  return f;
}

absl::Status Validate(const CollectConfig& c) {
  auto bad = [](const std::string& what) {
    return absl::InvalidArgumentError(absl::StrCat("collect: ", what));
  };
  if (c.task.empty()) return bad("no task given (e.g. lbf/8x8-2p-2f)");
  if (c.out_dir.empty()) return bad("no output directory given (--out DIR)");
  if (c.rollouts < 1)
    return bad(absl::StrCat("--rollouts must be >= 1, got ", c.rollouts));
  if (c.episodes_per_rollout < 1) {
    return bad(absl::StrCat("--episodes-per-rollout must be >= 1, got ",
                            c.episodes_per_rollout));
  }
  if (c.steps_per_rollout < 0) {
    return bad(absl::StrCat("--steps-per-rollout must be >= 0 (0 = off), got ",
                            c.steps_per_rollout));
  }
  if (c.threads < 1 || c.threads > 1024) {
    return bad(absl::StrCat("--threads must be in [1, 1024], got ", c.threads));
  }
  if (c.reference_episodes < 1) {
    return bad(absl::StrCat("reference episodes must be >= 1, got ",
                            c.reference_episodes));
  }
  if (!(c.quality_exponent > 0.0) || !std::isfinite(c.quality_exponent)) {
    return bad(
        absl::StrCat("quality exponent must be > 0, got ", c.quality_exponent));
  }
  if (c.compressor == Compressor::kZstd &&
      (c.compression_level < 1 || c.compression_level > 19)) {
    return bad(absl::StrCat("zstd level must be in [1, 19], got ",
                            c.compression_level));
  }
  if (c.chunk_target_bytes < 1024)
    return bad("chunk target must be >= 1024 bytes");
  return absl::OkStatus();
}

}  // namespace

TaskResolver RegistryTaskResolver() {
  return [](const std::string& name) { return envs::FindTask(name); };
}

double RolloutQuality(int rollout, int num_rollouts, double exponent) {
  if (num_rollouts <= 1) return 1.0;
  const double x = static_cast<double>(rollout) / (num_rollouts - 1);
  return std::pow(std::clamp(x, 0.0, 1.0), exponent);
}

absl::StatusOr<ReferenceReturn> ComputeReferenceReturn(const envs::Task& task,
                                                       uint64_t seed,
                                                       int episodes,
                                                       int threads) {
  if (!task.make_expert || !task.make_env) {
    return absl::FailedPreconditionError(absl::StrCat(
        "task ", task.name, " has no expert policy or env factory"));
  }
  if (episodes < 1) return absl::InvalidArgumentError("episodes must be >= 1");
  std::vector<double> returns(episodes);
  const int workers = std::max(1, std::min(threads, episodes));
  std::vector<std::unique_ptr<envs::Env>> envs(workers);
  RETURN_IF_ERROR(
      ParallelFor(episodes, workers, [&](int w, int e) -> absl::Status {
        if (envs[w] == nullptr) envs[w] = task.make_env(seed, 0);
        std::unique_ptr<envs::Policy> expert = task.make_expert();
        Rng rng(seed ^ kPolicySalt, static_cast<uint64_t>(e));
        return RunEpisode(task, *envs[w], *expert, seed,
                          static_cast<uint64_t>(e), rng, nullptr, &returns[e]);
      }));
  const ReturnStats s = Summarise(returns);
  ReferenceReturn ref;
  ref.mean = s.mean;
  ref.std = s.std;
  ref.episodes = episodes;
  ref.seed = seed;
  ref.policy = "expert";
  return ref;
}

absl::StatusOr<CollectSummary> CollectDataset(const CollectConfig& config,
                                              ProgressCallback progress) {
  const auto start_time = std::chrono::steady_clock::now();
  RETURN_IF_ERROR(Validate(config));
  TaskResolver resolve =
      config.resolve_task ? config.resolve_task : RegistryTaskResolver();
  ASSIGN_OR_RETURN(const envs::Task* task, resolve(config.task));
  if (!task->make_expert || !task->make_env) {
    return absl::FailedPreconditionError(absl::StrCat(
        "collect: task ", task->name,
        " has no scripted expert; cannot build the behaviour policy"));
  }
  const envs::EnvSpec& spec = task->spec;
  const std::string out = config.out_dir;
  const std::string partial = out + ".partial";
  if (Exists(out)) {
    return absl::AlreadyExistsError(
        absl::StrCat("collect: '", out,
                     "' already exists; choose another --out or delete it"));
  }
  const nlohmann::json fingerprint = Fingerprint(config);
  nlohmann::json state;  // resume state, if any
  if (Exists(partial)) {
    if (!Exists(partial + "/" + kPartialMarker)) {
      return absl::FailedPreconditionError(absl::StrCat(
          "collect: '", partial,
          "' exists but was not made by mtdata collect; remove it"));
    }
    auto text = ReadFile(partial + "/" + kStateFile);
    bool usable = false;
    if (text.ok()) {
      nlohmann::json s = nlohmann::json::parse(*text, nullptr, false);
      if (!s.is_discarded() &&
          s.value("config", nlohmann::json()) == fingerprint) {
        usable = true;
        state = std::move(s);
      } else if (!s.is_discarded() && config.resume) {
        return absl::FailedPreconditionError(
            absl::StrCat("collect: '", partial,
                         "' holds an interrupted collection with a different "
                         "configuration (",
                         s.value("config", nlohmann::json()).dump(),
                         "); rerun with the same arguments to resume, or pass "
                         "--restart to discard it"));
      }
    }
    if (!usable || !config.resume) {
      state = nlohmann::json();
      RETURN_IF_ERROR(RemoveAll(partial));
    }
  }

  // From here on, the inputs are valid and we write into `partial` only.
  const std::filesystem::path parent = std::filesystem::path(out).parent_path();
  if (!parent.empty()) RETURN_IF_ERROR(MakeDirs(parent.string()));
  if (Exists(partial)) {
    RETURN_IF_ERROR(
        WriteFileAtomic(partial + "/" + kPartialMarker, fingerprint.dump()));
  } else {
    // `partial` appears with its marker already inside (made as `.new`, then
    // renamed), so a kill at any moment leaves no unmarked `partial` behind
    // (one did, between mkdir and the marker, and failed every later attempt
    // on that cache); a leftover `.new` is ours to remove.
    const std::string fresh = partial + ".new";
    RETURN_IF_ERROR(RemoveAll(fresh));
    RETURN_IF_ERROR(MakeDirs(fresh));
    RETURN_IF_ERROR(
        WriteFileAtomic(fresh + "/" + kPartialMarker, fingerprint.dump()));
    if (std::rename(fresh.c_str(), partial.c_str()) != 0) {
      return absl::InternalError(absl::StrCat("collect: cannot rename '", fresh,
                                              "' to '", partial,
                                              "': ", std::strerror(errno)));
    }
  }

  DatasetWriter::Layout layout;
  layout.num_agents = spec.num_agents;
  layout.obs_dim = spec.obs_dim;
  layout.num_actions = spec.num_actions;
  layout.compressor = config.compressor;
  layout.level = config.compression_level;
  layout.chunk_target_bytes = config.chunk_target_bytes;
  ASSIGN_OR_RETURN(std::unique_ptr<DatasetWriter> writer,
                   DatasetWriter::Create(partial, layout));

  DatasetManifest manifest;
  manifest.task = task->name;
  manifest.family = task->family;
  manifest.task_config = task->config;
  manifest.num_agents = spec.num_agents;
  manifest.obs_dim = spec.obs_dim;
  manifest.num_actions = spec.num_actions;
  manifest.time_limit = spec.time_limit;
  manifest.seed = config.seed;
  manifest.rollouts = config.rollouts;
  manifest.episodes_per_rollout = config.episodes_per_rollout;
  manifest.episodes =
      static_cast<int64_t>(config.rollouts) * config.episodes_per_rollout;
  manifest.quality_schedule = {
      {"kind", "power"},
      {"exponent", config.quality_exponent},
      {"formula", "q_j = (j / (R - 1))^exponent, q = 1 if R = 1"},
      {"policy", "MakeQualityPolicy(expert, q_j)"}};
  manifest.collection = {
      {"tool", "mtdata collect"},
      {"config", fingerprint},
      {"threads_note", "the data do not depend on the thread count"},
      // Which binary collected it (docs/architecture.md "Provenance").
      {"provenance", BuildProvenance().ToJson()}};

  int first_rollout = 0;
  if (!state.is_null()) {
    try {
      first_rollout = state.at("rollouts_done").get<int>();
      // Temp files of atomic writes cut short by a kill (state, marker).
      std::error_code ec;
      for (const auto& entry :
           std::filesystem::directory_iterator(partial, ec)) {
        if (entry.path().filename().string().find(".tmp") !=
            std::string::npos) {
          std::filesystem::remove(entry.path(), ec);
        }
      }
      RETURN_IF_ERROR(writer->Restore(state.at("writer")));
      const auto& ref = state.at("reference");
      manifest.reference.mean = ref.at("mean").get<double>();
      manifest.reference.std = ref.at("std").get<double>();
      manifest.reference.episodes = ref.at("episodes").get<int>();
      manifest.reference.seed = ref.at("seed").get<uint64_t>();
    } catch (const std::exception& e) {
      return absl::DataLossError(
          absl::StrCat("collect: corrupt resume state in '", partial,
                       "': ", e.what(), "; pass --restart"));
    }
    // Checked as the manifest's list is: one entry per rollout done, covering
    // the rows the writer restored. Unchecked, a bad list would finish a
    // dataset that ReadManifest then rejects.
    absl::StatusOr<std::vector<CheckpointStats>> done =
        CheckpointsFromJson(state.value("checkpoints", nlohmann::json()),
                            first_rollout, writer->rows(), kStateFile);
    if (!done.ok()) {
      return absl::DataLossError(
          absl::StrCat("collect: corrupt resume state in '", partial,
                       "': ", done.status().message(), "; pass --restart"));
    }
    manifest.checkpoints = *std::move(done);
    MT_LOG(INFO) << "resuming " << task->name << " at rollout " << first_rollout
                 << " of " << config.rollouts << " from " << partial;
  } else {
    Progress ref_progress(absl::StrCat("reference ", task->name),
                          config.reference_episodes, "episodes",
                          config.show_progress);
    ASSIGN_OR_RETURN(
        manifest.reference,
        ComputeReferenceReturn(*task, kReferenceSeed, config.reference_episodes,
                               config.threads));
    ref_progress.Set(config.reference_episodes);
    ref_progress.Finish();
  }

  const int E = config.episodes_per_rollout;
  const int workers = std::max(1, std::min(config.threads, E));
  std::vector<EpisodeBuffer> buffers(E);
  std::vector<std::unique_ptr<envs::Env>> envs(workers);
  std::vector<int32_t> rollout_column;
  std::vector<double> returns(E);
  Progress bar(absl::StrCat("collect ", task->name),
               static_cast<int64_t>(config.rollouts) * E, "episodes",
               config.show_progress);
  bar.Set(static_cast<int64_t>(first_rollout) * E);
  const auto rollout_start = std::chrono::steady_clock::now();

  for (int j = first_rollout; j < config.rollouts; ++j) {
    const double q =
        RolloutQuality(j, config.rollouts, config.quality_exponent);
    const uint64_t rollout_seed =
        DeriveSeed(config.seed, static_cast<uint64_t>(j));
    CheckpointStats cp;
    cp.rollout = j;
    cp.quality = q;
    cp.first_row = writer->rows();
    std::vector<double> kept_returns;
    // Waves of E episodes; without a budget exactly one wave. Episode
    // `first + e` has the same seeds whatever the wave split or thread count.
    for (int64_t first = 0;; first += E) {
      RETURN_IF_ERROR(
          ParallelFor(E, workers, [&](int w, int e) -> absl::Status {
            if (envs[w] == nullptr) envs[w] = task->make_env(rollout_seed, 0);
            std::unique_ptr<envs::Policy> policy =
                envs::MakeQualityPolicy(task->make_expert(), q);
            const uint64_t episode = static_cast<uint64_t>(first + e);
            Rng rng(rollout_seed ^ kPolicySalt, episode);
            buffers[e].Clear();
            return RunEpisode(*task, *envs[w], *policy, rollout_seed, episode,
                              rng, &buffers[e], &returns[e]);
          }));
      bool reached = false;
      for (int e = 0; e < E && !reached; ++e) {
        const EpisodeBuffer& b = buffers[e];
        rollout_column.assign(static_cast<size_t>(b.steps), j);
        RETURN_IF_ERROR(writer->Append(b.steps, b.obs.data(), b.actions.data(),
                                       b.legal.data(), b.rewards.data(),
                                       b.team.data(), b.term.data(),
                                       b.trunc.data(), rollout_column.data()));
        cp.timesteps += b.steps;
        ++cp.episodes;
        kept_returns.push_back(returns[e]);
        reached = config.steps_per_rollout > 0 &&
                  cp.timesteps >= config.steps_per_rollout;
      }
      if (config.steps_per_rollout == 0 || reached) break;
    }
    const ReturnStats rs = Summarise(kept_returns);
    cp.return_mean = rs.mean;
    cp.return_std = rs.std;
    cp.return_min = rs.min;
    cp.return_max = rs.max;
    manifest.checkpoints.push_back(cp);

    ASSIGN_OR_RETURN(nlohmann::json writer_state, writer->Commit());
    // The rollout's chunks are durable before the state that claims them.
    RETURN_IF_ERROR(SyncFilesystem(partial));
    nlohmann::json new_state = {
        {"config", fingerprint},
        {"rollouts_done", j + 1},
        {"writer", std::move(writer_state)},
        {"checkpoints", CheckpointsToJson(manifest.checkpoints)},
        {"reference",
         {{"mean", manifest.reference.mean},
          {"std", manifest.reference.std},
          {"episodes", manifest.reference.episodes},
          {"seed", manifest.reference.seed}}}};
    RETURN_IF_ERROR(
        WriteFileAtomic(partial + "/" + kStateFile, new_state.dump()));
    bar.Add(E);
    if (progress) {
      CollectProgress p;
      p.rollouts_done = j + 1;
      p.rollouts_total = config.rollouts;
      for (const CheckpointStats& c : manifest.checkpoints)
        p.episodes_done += c.episodes;
      p.episodes_total = static_cast<int64_t>(config.rollouts) * E;
      p.timesteps_total = config.rollouts * config.steps_per_rollout;
      p.timesteps = writer->rows();
      if (!progress(p) && j + 1 < config.rollouts) {
        return absl::CancelledError(absl::StrCat(
            "collect: stopped after rollout ", j + 1, " of ", config.rollouts,
            "; '", partial, "' is kept, rerun to resume"));
      }
    }
  }
  bar.Finish();
  const double rollout_seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() -
                                    rollout_start)
          .count();

  manifest.episodes = 0;
  for (const CheckpointStats& c : manifest.checkpoints)
    manifest.episodes += c.episodes;
  RETURN_IF_ERROR(writer->Finish(&manifest));
  RETURN_IF_ERROR(SyncFilesystem(partial));
  // Killed after this: `.partial` has its marker but no state, so a rerun
  // starts afresh (never a half-finished rename).
  RETURN_IF_ERROR(RemoveAll(partial + "/" + kStateFile));
  if (Exists(out)) {
    return absl::AlreadyExistsError(absl::StrCat(
        "collect: '", out, "' appeared during collection; result left in '",
        partial, "'"));
  }
  if (std::rename(partial.c_str(), out.c_str()) != 0) {
    return absl::InternalError(absl::StrCat("collect: cannot rename '", partial,
                                            "' to '", out,
                                            "': ", std::strerror(errno)));
  }
  RETURN_IF_ERROR(RemoveAll(out + "/" + kPartialMarker));
  CollectSummary summary;
  summary.out_dir = out;
  summary.manifest = std::move(manifest);
  summary.resumed_from_rollout = first_rollout;
  summary.seconds = std::chrono::duration<double>(
                        std::chrono::steady_clock::now() - start_time)
                        .count();
  int64_t collected = 0;
  for (const CheckpointStats& c : summary.manifest.checkpoints) {
    if (c.rollout >= first_rollout) collected += c.episodes;
  }
  summary.episodes_per_second =
      rollout_seconds > 0 ? collected / rollout_seconds : 0.0;
  return summary;
}

}  // namespace mtmarl::data
