#include "worker/data/sampler.h"

#include <algorithm>
#include <condition_variable>
#include <cstring>
#include <deque>
#include <list>
#include <mutex>
#include <thread>
#include <unordered_map>
#include <utility>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/status_macros.h"
#include "envs/registry/registry.h"

namespace mtmarl::data {

struct Sampler::TaskData {
  std::string dir;
  std::unique_ptr<DatasetReader> reader;
  const envs::Task* task = nullptr;
  int layout_index = -1;
  int n = 0, o = 0, a = 0;
  std::vector<int> rollouts;  // selected, ascending
  struct Segment {
    int64_t begin = 0;    // first row
    int64_t windows = 0;  // starts in [begin, begin + windows)
  };
  std::vector<Segment> segments;
  std::vector<int64_t> cum_windows;  // inclusive prefix sums over segments
  int64_t num_windows = 0;
  int64_t selected_rows = 0;

  int64_t StartOf(int64_t u) const {
    const size_t s =
        std::upper_bound(cum_windows.begin(), cum_windows.end(), u) -
        cum_windows.begin();
    const int64_t before = s == 0 ? 0 : cum_windows[s - 1];
    return segments[s].begin + (u - before);
  }
};

struct Sampler::Cache {
  using Value = std::shared_ptr<const std::vector<uint8_t>>;
  std::mutex mu;
  int64_t budget = 0;
  int64_t used = 0;
  std::list<std::pair<uint64_t, Value>> lru;  // front = most recent
  std::unordered_map<uint64_t, std::list<std::pair<uint64_t, Value>>::iterator>
      index;
};

struct Sampler::Prefetcher {
  std::thread thread;
  std::mutex mu;
  std::condition_variable cv;
  std::deque<std::unique_ptr<Batch>> ready;
  std::deque<std::unique_ptr<Batch>> free;
  absl::Status error;
  bool stop = false;
};

namespace {

// Native rows of one window.
struct Scratch {
  std::vector<float> obs;
  std::vector<uint8_t> legal;
  std::vector<int32_t> actions;
  std::vector<float> team;
  std::vector<uint8_t> term, trunc;
};

std::vector<int> SelectRollouts(int num_rollouts, int max_rollouts,
                                QualityFilter quality) {
  std::vector<int> picked;
  if (max_rollouts <= 0 || max_rollouts >= num_rollouts) {
    for (int j = 0; j < num_rollouts; ++j) picked.push_back(j);
  } else if (max_rollouts == 1) {
    picked.push_back(num_rollouts - 1);  // the final checkpoint
  } else {
    for (int k = 0; k < max_rollouts; ++k) {
      // Evenly spaced, first and last included; strictly increasing because
      // max_rollouts < num_rollouts.
      const int64_t j = (static_cast<int64_t>(k) * (num_rollouts - 1) * 2 +
                         (max_rollouts - 1)) /
                        (2 * static_cast<int64_t>(max_rollouts - 1));
      picked.push_back(static_cast<int>(j));
    }
  }
  std::vector<int> out;
  for (int j : picked) {
    if (RolloutInSubset(j, num_rollouts, quality)) out.push_back(j);
  }
  return out;
}

}  // namespace

const char* TaskSamplingName(TaskSampling sampling) {
  switch (sampling) {
    case TaskSampling::kBalanced:
      return "balanced";
    case TaskSampling::kOneTask:
      return "one_task";
    case TaskSampling::kProportional:
      return "proportional";
  }
  return "?";
}

absl::StatusOr<TaskSampling> ParseTaskSampling(const std::string& name) {
  for (TaskSampling t : {TaskSampling::kBalanced, TaskSampling::kOneTask,
                         TaskSampling::kProportional}) {
    if (name == TaskSamplingName(t)) return t;
  }
  return absl::InvalidArgumentError(
      absl::StrCat("unknown task sampling '", name,
                   "'; expected balanced (the paper), one_task (its ablation: "
                   "one task per update) or proportional"));
}

Sampler::Sampler() = default;

Sampler::~Sampler() {
  if (prefetcher_ != nullptr) {
    {
      std::lock_guard<std::mutex> lock(prefetcher_->mu);
      prefetcher_->stop = true;
    }
    prefetcher_->cv.notify_all();
    if (prefetcher_->thread.joinable()) prefetcher_->thread.join();
  }
}

const envs::Task& Sampler::task(int i) const { return *tasks_[i]->task; }
const DatasetManifest& Sampler::manifest(int i) const {
  return tasks_[i]->reader->manifest();
}
int64_t Sampler::num_windows(int i) const { return tasks_[i]->num_windows; }
int64_t Sampler::selected_rows(int i) const { return tasks_[i]->selected_rows; }
const std::vector<int>& Sampler::selected_rollouts(int i) const {
  return tasks_[i]->rollouts;
}

absl::StatusOr<std::unique_ptr<Sampler>> Sampler::Create(
    const SamplerConfig& config, std::vector<std::string> dataset_dirs) {
  auto bad = [](const std::string& what) {
    return absl::InvalidArgumentError(absl::StrCat("sampler: ", what));
  };
  if (dataset_dirs.empty()) return bad("no dataset directories given");
  if (config.batch_size < 1)
    return bad(
        absl::StrCat("batch_size must be >= 1, got ", config.batch_size));
  if (config.seq_len < 1)
    return bad(absl::StrCat("seq_len must be >= 1, got ", config.seq_len));
  if (config.max_rollouts < 0)
    return bad("max_rollouts must be >= 0 (0 = all)");
  if (config.prefetch < 0 || config.prefetch > 64)
    return bad("prefetch must be in [0, 64]");
  if (config.cache_bytes < 0) return bad("cache_bytes must be >= 0");
  const int M = static_cast<int>(dataset_dirs.size());
  if (config.task_sampling == TaskSampling::kBalanced &&
      config.batch_size < M) {
    return bad(absl::StrCat(
        "batch_size ", config.batch_size, " < ", M,
        " tasks: task-balanced batching needs at least one sequence per task; "
        "raise batch_size or use fewer datasets"));
  }
  TaskResolver resolve =
      config.resolve_task ? config.resolve_task : RegistryTaskResolver();

  auto s = std::unique_ptr<Sampler>(new Sampler());
  s->config_ = config;
  for (int m = 0; m < M; ++m) {
    auto td = std::make_unique<TaskData>();
    td->dir = dataset_dirs[m];
    ASSIGN_OR_RETURN(td->reader, DatasetReader::Open(td->dir));
    const DatasetManifest& man = td->reader->manifest();
    if (m > 0 && man.family != s->tasks_[0]->reader->manifest().family) {
      return bad(absl::StrCat("dataset '", td->dir, "' is of env '", man.family,
                              "' but '", s->tasks_[0]->dir, "' is of env '",
                              s->tasks_[0]->reader->manifest().family,
                              "'; one sampler takes the tasks of one env"));
    }
    for (const auto& other : s->tasks_) {
      if (other->reader->manifest().task == man.task) {
        return bad(absl::StrCat("task ", man.task, " given twice ('",
                                other->dir, "' and '", td->dir,
                                "'); pass one dataset per task"));
      }
    }
    auto task = resolve(man.task);
    if (!task.ok())
      return Annotate(task.status(), absl::StrCat("dataset '", td->dir, "'"));
    td->task = *task;
    const envs::EnvSpec& spec = td->task->spec;
    if (spec.num_agents != man.num_agents || spec.obs_dim != man.obs_dim ||
        spec.num_actions != man.num_actions) {
      return absl::FailedPreconditionError(absl::StrCat(
          "sampler: dataset '", td->dir, "' has (agents, obs, actions) = (",
          man.num_agents, ", ", man.obs_dim, ", ", man.num_actions,
          ") but task ", man.task, " is (", spec.num_agents, ", ", spec.obs_dim,
          ", ", spec.num_actions, ") in this build; recollect the dataset"));
    }
    td->n = man.num_agents, td->o = man.obs_dim, td->a = man.num_actions;
    td->rollouts =
        SelectRollouts(man.rollouts, config.max_rollouts, config.quality);
    for (int j : td->rollouts) {
      const CheckpointStats& c = man.checkpoints[j];
      td->selected_rows += c.timesteps;
      if (!td->segments.empty()) {
        TaskData::Segment& last = td->segments.back();
        // Merge with the previous segment when contiguous (windows + T - 1 =
        // rows).
        if (last.begin + last.windows + config.seq_len - 1 == c.first_row) {
          last.windows += c.timesteps;
          continue;
        }
      }
      const int64_t w = c.timesteps - config.seq_len + 1;
      td->segments.push_back({c.first_row, w});
    }
    // Drop segments too short for one window (a merge never shortens).
    std::vector<TaskData::Segment> kept;
    for (const auto& seg : td->segments) {
      if (seg.windows > 0) kept.push_back(seg);
    }
    td->segments = std::move(kept);
    for (const auto& seg : td->segments) {
      td->num_windows += seg.windows;
      td->cum_windows.push_back(td->num_windows);
    }
    if (td->num_windows == 0) {
      return bad(absl::StrCat(
          "dataset '", td->dir, "' has no window of ", config.seq_len,
          " steps within the selected rollouts (quality ",
          QualityFilterName(config.quality), ", max_rollouts ",
          config.max_rollouts, ", ", td->rollouts.size(), " selected)"));
    }
    s->tasks_.push_back(std::move(td));
  }

  // Layout over the datasets' tasks plus the rest of the env's tasks.
  std::vector<const envs::Task*> layout_tasks;
  std::vector<std::string> names;
  for (const auto& td : s->tasks_) {
    layout_tasks.push_back(td->task);
    names.push_back(td->task->name);
  }
  auto add = [&](const envs::Task* t) {
    if (std::find(names.begin(), names.end(), t->name) != names.end()) return;
    names.push_back(t->name);
    layout_tasks.push_back(t);
  };
  const std::string& family = s->tasks_[0]->reader->manifest().family;
  for (const auto& td : s->tasks_) {
    if (td->task->variant != s->tasks_[0]->task->variant) {
      return bad(absl::StrCat(
          "datasets of ", s->tasks_[0]->task->name, " and ", td->task->name,
          " have different observations (variant '",
          s->tasks_[0]->task->variant, "' vs '", td->task->variant, "')"));
    }
  }
  if (config.layout_scope == SamplerConfig::LayoutScope::kFamily) {
    // The family's tasks of the datasets' observation variant (the paper's
    // tasks, or e.g. their LBF grid-observation twins).
    const std::vector<const envs::Task*> all =
        envs::LayoutTasksFor(*s->tasks_[0]->task);
    if (all.empty()) {
      return absl::FailedPreconditionError(
          absl::StrCat("sampler: env '", family,
                       "' has no registered tasks to define the layout; use "
                       "LayoutScope::kDatasets"));
    }
    for (const envs::Task* t : all) add(t);
  }
  for (const std::string& name : config.extra_layout_tasks) {
    auto t = resolve(name);
    if (!t.ok()) return Annotate(t.status(), "sampler: extra layout task");
    if ((*t)->family != family) {
      return bad(absl::StrCat("extra layout task ", name, " is not of env '",
                              family, "'"));
    }
    add(*t);
  }
  auto layout = envs::FamilyLayout::Create(layout_tasks, config.with_agent_id);
  if (!layout.ok()) return Annotate(layout.status(), "sampler");
  s->layout_ = std::make_unique<envs::FamilyLayout>(std::move(layout).value());
  for (auto& td : s->tasks_) td->layout_index = s->layout_->IndexOf(td->task);

  if (config.obs_standardisation.enabled() &&
      config.obs_standardisation.width() != s->layout_->obs_width()) {
    return bad(absl::StrCat("obs_standardisation has ",
                            config.obs_standardisation.width(),
                            " features, the layout ", s->layout_->obs_width()));
  }
  s->cache_ = std::make_unique<Cache>();
  s->cache_->budget = config.cache_bytes;
  s->window_rng_.Seed(config.seed, 0);
  s->perm_rng_.Seed(config.seed, 1);
  s->perm_.resize(s->layout_->max_agents());
  if (config.prefetch > 0) {
    s->prefetcher_ = std::make_unique<Prefetcher>();
    Sampler* self = s.get();
    s->prefetcher_->thread = std::thread([self] {
      Prefetcher& p = *self->prefetcher_;
      for (;;) {
        std::unique_ptr<Batch> b;
        {
          std::unique_lock<std::mutex> lock(p.mu);
          p.cv.wait(lock, [&] {
            return p.stop ||
                   static_cast<int>(p.ready.size()) < self->config_.prefetch;
          });
          if (p.stop) return;
          if (!p.free.empty()) {
            b = std::move(p.free.front());
            p.free.pop_front();
          }
        }
        if (b == nullptr) b = std::make_unique<Batch>();
        absl::Status st = self->Fill(b.get());
        {
          std::lock_guard<std::mutex> lock(p.mu);
          if (!st.ok()) {
            p.error = st;
            p.cv.notify_all();
            return;
          }
          p.ready.push_back(std::move(b));
        }
        p.cv.notify_all();
      }
    });
  }
  return s;
}

absl::Status Sampler::Next(Batch* out) {
  if (prefetcher_ == nullptr) {
    if (sync_error_.ok()) sync_error_ = Fill(out);
    return sync_error_;
  }
  Prefetcher& p = *prefetcher_;
  std::unique_ptr<Batch> b;
  {
    std::unique_lock<std::mutex> lock(p.mu);
    p.cv.wait(lock, [&] { return !p.ready.empty() || !p.error.ok(); });
    if (p.ready.empty()) return p.error;
    b = std::move(p.ready.front());
    p.ready.pop_front();
    std::swap(*out, *b);
    p.free.push_back(std::move(b));
  }
  p.cv.notify_all();
  return absl::OkStatus();
}

absl::StatusOr<const uint8_t*> Sampler::Chunk(
    int task, Field field, int64_t chunk,
    std::shared_ptr<const std::vector<uint8_t>>* hold) {
  const ArrayReader& array = tasks_[task]->reader->array(field);
  if (array.meta().compressor == Compressor::kNone)
    return array.MapChunk(chunk);
  const uint64_t key = (static_cast<uint64_t>(task) << 40) |
                       (static_cast<uint64_t>(field) << 34) |
                       static_cast<uint64_t>(chunk);
  Cache& c = *cache_;
  {
    std::lock_guard<std::mutex> lock(c.mu);
    auto it = c.index.find(key);
    if (it != c.index.end()) {
      c.lru.splice(c.lru.begin(), c.lru, it->second);
      *hold = it->second->second;
      return (*hold)->data();
    }
  }
  auto data = std::make_shared<std::vector<uint8_t>>();
  RETURN_IF_ERROR(array.ReadChunk(chunk, data.get()));
  *hold = data;
  std::lock_guard<std::mutex> lock(c.mu);
  if (c.index.find(key) == c.index.end()) {
    c.lru.emplace_front(key, data);
    c.index[key] = c.lru.begin();
    c.used += static_cast<int64_t>(data->size());
    while (c.used > c.budget && c.lru.size() > 1) {
      c.used -= static_cast<int64_t>(c.lru.back().second->size());
      c.index.erase(c.lru.back().first);
      c.lru.pop_back();
    }
  }
  return (*hold)->data();
}

absl::Status Sampler::CopyRows(int task, Field field, int64_t start, int64_t n,
                               uint8_t* dst) {
  const ArrayMeta& meta = tasks_[task]->reader->array(field).meta();
  const int64_t cr = meta.chunk_rows(), rb = meta.row_bytes();
  std::shared_ptr<const std::vector<uint8_t>> hold;
  while (n > 0) {
    const int64_t c = start / cr, off = start % cr;
    const int64_t take = std::min(n, cr - off);
    ASSIGN_OR_RETURN(const uint8_t* data, Chunk(task, field, c, &hold));
    std::memcpy(dst, data + off * rb, static_cast<size_t>(take * rb));
    dst += take * rb;
    start += take;
    n -= take;
  }
  return absl::OkStatus();
}

namespace {

// Writes window rows (native, in `sc`) of a task into slot b of `out`, with
// output slot k holding source agent perm[k] (>= n: a padded slot).
void WriteWindow(const envs::FamilyLayout& layout, int layout_index, int n,
                 int o, int a, bool mask_padding,
                 const ObsStandardisation& standardise, const Scratch& sc,
                 const int* perm, Batch* out, int b) {
  const int T = out->seq_len, N = out->num_agents, O = out->obs_width,
            A = out->num_actions;
  for (int t = 0; t < T; ++t) {
    const size_t bt = static_cast<size_t>(b) * T + t;
    for (int k = 0; k < N; ++k) {
      const int src = perm[k];
      const size_t slot = bt * N + k;
      float* orow = out->obs.data() + slot * O;
      uint8_t* lrow = out->legal.data() + slot * A;
      if (src < n) {
        const size_t native = static_cast<size_t>(t) * n + src;
        layout.PadObservation(
            layout_index, src,
            absl::MakeConstSpan(sc.obs.data() + native * o, o),
            absl::MakeSpan(orow, O));
        if (standardise.enabled()) standardise.ApplyRow(orow);
        std::memcpy(lrow, sc.legal.data() + native * a, a);
        std::fill(lrow + a, lrow + A, uint8_t{0});
        out->actions[slot] = sc.actions[native];
        out->rewards[slot] = sc.team[t];
        out->agent_mask[slot] = 1;
      } else {
        std::fill(orow, orow + O, 0.f);
        std::fill(lrow, lrow + A, uint8_t{0});
        lrow[0] = 1;
        out->actions[slot] = 0;
        out->rewards[slot] = 0.f;
        out->agent_mask[slot] = mask_padding ? 0 : 1;
      }
    }
    out->terminated[bt] = sc.term[t];
    out->truncated[bt] = sc.trunc[t];
  }
}

}  // namespace

absl::StatusOr<ObsStandardisation> Sampler::ComputeObsStandardisation(
    int64_t max_rows_per_task) {
  if (max_rows_per_task < 1)
    return absl::InvalidArgumentError("max_rows_per_task must be >= 1");
  const int O = layout_->obs_width();
  ObsStatsAccumulator acc(O);
  std::vector<float> native, padded(O);
  for (int m = 0; m < num_tasks(); ++m) {
    const TaskData& td = *tasks_[m];
    acc.BeginTask();
    native.resize(static_cast<size_t>(td.n) * td.o);
    const int64_t stride = std::max<int64_t>(
        1, (td.selected_rows + max_rows_per_task - 1) / max_rows_per_task);
    int64_t k = 0;  // index over the selected rows
    for (int j : td.rollouts) {
      const CheckpointStats& c = td.reader->manifest().checkpoints[j];
      // Rows k in this rollout with k % stride == 0.
      int64_t first = (stride - k % stride) % stride;
      for (int64_t r = first; r < c.timesteps; r += stride) {
        RETURN_IF_ERROR(CopyRows(m, kObservations, c.first_row + r, 1,
                                 reinterpret_cast<uint8_t*>(native.data())));
        for (int i = 0; i < td.n; ++i) {
          layout_->PadObservation(
              td.layout_index, i,
              absl::MakeConstSpan(native.data() + static_cast<size_t>(i) * td.o,
                                  td.o),
              absl::MakeSpan(padded));
          acc.AddRow(padded.data());
        }
      }
      k += c.timesteps;
    }
  }
  return acc.Finish(0, layout_->with_agent_id() ? layout_->max_agents() : 0);
}

absl::Status Sampler::ReadWindow(int task, int64_t start, Batch* out,
                                 int slot) {
  if (task < 0 || task >= num_tasks()) {
    return absl::OutOfRangeError(
        absl::StrCat("sampler: task ", task, " out of range"));
  }
  const TaskData& td = *tasks_[task];
  const int T = config_.seq_len;
  if (start < 0 || start + T > td.reader->rows()) {
    return absl::OutOfRangeError(
        absl::StrCat("sampler: window at ", start, " outside dataset"));
  }
  if (slot < 0 || slot >= out->batch_size || out->seq_len != T ||
      out->num_agents != layout_->max_agents() ||
      out->obs_width != layout_->obs_width() ||
      out->num_actions != layout_->max_actions()) {
    return absl::InvalidArgumentError(
        "sampler: ReadWindow batch not sized for this sampler");
  }
  std::vector<int> identity(layout_->max_agents());
  for (size_t k = 0; k < identity.size(); ++k)
    identity[k] = static_cast<int>(k);
  Scratch sc;
  sc.obs.resize(static_cast<size_t>(T) * td.n * td.o);
  sc.legal.resize(static_cast<size_t>(T) * td.n * td.a);
  sc.actions.resize(static_cast<size_t>(T) * td.n);
  sc.team.resize(T);
  sc.term.resize(T);
  sc.trunc.resize(T);
  RETURN_IF_ERROR(CopyRows(task, kObservations, start, T,
                           reinterpret_cast<uint8_t*>(sc.obs.data())));
  RETURN_IF_ERROR(CopyRows(task, kLegal, start, T, sc.legal.data()));
  RETURN_IF_ERROR(CopyRows(task, kActions, start, T,
                           reinterpret_cast<uint8_t*>(sc.actions.data())));
  RETURN_IF_ERROR(CopyRows(task, kTeamRewards, start, T,
                           reinterpret_cast<uint8_t*>(sc.team.data())));
  RETURN_IF_ERROR(CopyRows(task, kTerminated, start, T, sc.term.data()));
  RETURN_IF_ERROR(CopyRows(task, kTruncated, start, T, sc.trunc.data()));
  WriteWindow(*layout_, td.layout_index, td.n, td.o, td.a, config_.mask_padding,
              config_.obs_standardisation, sc, identity.data(), out, slot);
  out->task_index[slot] = task;
  out->num_valid_agents[slot] = td.n;
  out->start_row[slot] = start;
  return absl::OkStatus();
}

absl::Status Sampler::Fill(Batch* out) {
  const int B = config_.batch_size, T = config_.seq_len, M = num_tasks();
  const int N = layout_->max_agents();
  out->Resize(B, T, N, layout_->obs_width(), layout_->max_actions());

  // Tasks of the B slots.
  std::vector<int> slot_task(B);
  std::vector<int64_t> slot_start(B);
  if (config_.task_sampling == TaskSampling::kOneTask) {
    const int m = static_cast<int>(window_rng_.Below(static_cast<uint64_t>(M)));
    for (int b = 0; b < B; ++b) {
      slot_task[b] = m;
      slot_start[b] = tasks_[m]->StartOf(static_cast<int64_t>(
          window_rng_.Below(static_cast<uint64_t>(tasks_[m]->num_windows))));
    }
  } else if (config_.task_sampling == TaskSampling::kBalanced) {
    const int q = B / M, r = B - q * M;
    std::vector<int> count(M, q);
    for (int k = 0; k < r; ++k) ++count[(remainder_counter_ + k) % M];
    remainder_counter_ = (remainder_counter_ + r) % M;
    int b = 0;
    for (int m = 0; m < M; ++m) {
      for (int i = 0; i < count[m]; ++i, ++b) {
        slot_task[b] = m;
        slot_start[b] = tasks_[m]->StartOf(static_cast<int64_t>(
            window_rng_.Below(static_cast<uint64_t>(tasks_[m]->num_windows))));
      }
    }
  } else {
    int64_t total = 0;
    for (const auto& td : tasks_) total += td->num_windows;
    for (int b = 0; b < B; ++b) {
      int64_t u =
          static_cast<int64_t>(window_rng_.Below(static_cast<uint64_t>(total)));
      int m = 0;
      while (u >= tasks_[m]->num_windows) u -= tasks_[m++]->num_windows;
      slot_task[b] = m;
      slot_start[b] = tasks_[m]->StartOf(u);
    }
  }

  // The batch-wide permutation (docs/models.md, 'Losses').
  for (int k = 0; k < N; ++k) perm_[k] = k;
  auto shuffle_prefix = [&](int n) {
    for (int i = n - 1; i > 0; --i) {
      const int j =
          static_cast<int>(perm_rng_.Below(static_cast<uint64_t>(i + 1)));
      std::swap(perm_[i], perm_[j]);
    }
  };
  const bool per_sequence = config_.shuffle_agents && config_.pads_last;
  if (config_.shuffle_agents && !config_.pads_last) shuffle_prefix(N);

  Scratch sc;
  std::swap(sc.obs, obs_scratch_);
  std::swap(sc.legal, legal_scratch_);
  absl::Status status;
  for (int b = 0; b < B && status.ok(); ++b) {
    const int m = slot_task[b];
    const TaskData& td = *tasks_[m];
    const int64_t start = slot_start[b];
    sc.obs.resize(static_cast<size_t>(T) * td.n * td.o);
    sc.legal.resize(static_cast<size_t>(T) * td.n * td.a);
    sc.actions.resize(static_cast<size_t>(T) * td.n);
    sc.team.resize(T);
    sc.term.resize(T);
    sc.trunc.resize(T);
    status.Update(CopyRows(m, kObservations, start, T,
                           reinterpret_cast<uint8_t*>(sc.obs.data())));
    status.Update(CopyRows(m, kLegal, start, T, sc.legal.data()));
    status.Update(CopyRows(m, kActions, start, T,
                           reinterpret_cast<uint8_t*>(sc.actions.data())));
    status.Update(CopyRows(m, kTeamRewards, start, T,
                           reinterpret_cast<uint8_t*>(sc.team.data())));
    status.Update(CopyRows(m, kTerminated, start, T, sc.term.data()));
    status.Update(CopyRows(m, kTruncated, start, T, sc.trunc.data()));
    if (!status.ok()) break;
    if (per_sequence) {
      for (int k = 0; k < N; ++k) perm_[k] = k;
      shuffle_prefix(td.n);
    }
    WriteWindow(*layout_, td.layout_index, td.n, td.o, td.a,
                config_.mask_padding, config_.obs_standardisation, sc,
                perm_.data(), out, b);
    out->task_index[b] = m;
    out->num_valid_agents[b] = td.n;
    out->start_row[b] = start;
  }
  std::swap(sc.obs, obs_scratch_);
  std::swap(sc.legal, legal_scratch_);
  return status;
}

}  // namespace mtmarl::data
