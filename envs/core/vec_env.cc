#include "envs/core/vec_env.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <mutex>
#include <thread>

#include "absl/strings/str_cat.h"
#include "envs/core/vec_env_writer.h"

namespace mtmarl::envs {

namespace {

struct Instance {
  const Task* task = nullptr;
  int task_index = 0;
  int num_agents = 0;
  int num_actions = 0;
  std::unique_ptr<Env> env;
  // Set when the env writes padded rows itself (then `obs` stays empty).
  const PaddedObservationWriter* writer = nullptr;
  // Masks go straight into the batch when num_actions == the layout's
  // (then `masks` stays empty).
  bool direct_masks = false;
  std::vector<float> obs;        // [N, obs_dim] scratch, generic path only
  std::vector<uint8_t> masks;    // [N, A] scratch, generic path only
  std::vector<int32_t> actions;  // [N]
  double episode_return = 0.0;
  int episode_length = 0;
  double last_return = 0.0;
  int last_length = 0;
  int64_t finished = 0;
  EpisodeInfo last_info;
};

inline void CpuRelax() {
#if defined(__x86_64__) || defined(__i386__)
  __builtin_ia32_pause();
#elif defined(__aarch64__)
  asm volatile("yield" ::: "memory");
#endif
}

// Spins until `done()` or `budget` has passed; returns done(). The first
// kPureSpin only pauses: a hand-off on a quiet machine takes well under that,
// and a sched_yield there (about a microsecond in a VM) was most of the
// worker's wake-up latency. After that it yields the core between rounds of
// pauses, so on an oversubscribed machine (more runnable threads than cores)
// a spinning thread hands its core to the thread it waits for instead of
// burning the time slice.
constexpr std::chrono::microseconds kPureSpin{4};

template <typename Pred>
bool SpinUntil(Pred done, std::chrono::nanoseconds budget) {
  if (done()) return true;
  if (budget.count() <= 0) return false;
  const auto start = std::chrono::steady_clock::now();
  const auto deadline = start + budget;
  const auto pure_end =
      start + std::min<std::chrono::nanoseconds>(budget, kPureSpin);
  do {
    for (int k = 0; k < 16; ++k) {
      if (done()) return true;
      CpuRelax();
    }
  } while (std::chrono::steady_clock::now() < pure_end);
  for (;;) {
    for (int k = 0; k < 64; ++k) {
      if (done()) return true;
      CpuRelax();
    }
    std::this_thread::yield();
    if (done()) return true;
    if (std::chrono::steady_clock::now() >= deadline) return false;
  }
}

}  // namespace

// One slice's chunks still to step in this step, [front, back) in chunk
// units: bits 16-31 front, bits 0-15 back, tagged with the step's generation
// (high 32 bits) so a thread still scanning a finished step cannot claim into
// the next one; on its own cache line.
struct alignas(64) Cursor {
  std::atomic<uint64_t> state{0};
};
constexpr int kMaxChunksPerSlice = 0xffff;

struct VecEnv::Impl {
  FamilyLayout layout;
  VecEnvConfig config;
  std::vector<Instance> instances;

  // Thread pool. Slice w of K is instances [slice_begin[w], slice_begin[w+1])
  // (balanced by agents), its home thread's. A step: the caller resets every
  // slice's cursor (tagged with the new generation), bumps `generation` and
  // steps its own slice; each thread claims chunks of its own slice from the
  // front, then steals chunks left in the other slices from their back, and
  // adds what it stepped to `stepped`. The step ends when stepped == B.
  // Stealing means a worker that is not scheduled (a busy machine) delays the
  // step by at most the chunk it holds. Stealing from the back means that
  // when one core is steadily slower (a VM's vCPUs often are), the faster
  // thread takes the same last chunks of the slower one's slice step after
  // step, so those instances settle on its core; stolen from the front, they
  // were different instances every step, and each one's state and rows
  // crossed the cores twice a step, which made the slower thread slower
  // still. Waiters spin up to spin_budget, then block on the condition
  // variables; `sleepers` / `caller_waiting` tell the other side whether it
  // must notify (seq_cst on both sides, so a wake-up is never lost).
  std::vector<std::thread> workers;
  int num_slices = 1;  // workers.size() + 1, fixed before the threads start
  std::vector<int> slice_begin;
  int chunk = 1;
  std::unique_ptr<Cursor[]> cursors;
  std::chrono::nanoseconds spin_budget{0};
  std::mutex mu;
  std::condition_variable start_cv;
  std::condition_variable done_cv;
  std::atomic<uint64_t> generation{0};
  alignas(64) std::atomic<int> stepped{0};
  alignas(64) std::atomic<int> sleepers{0};
  std::atomic<bool> caller_waiting{false};
  std::atomic<bool> stop{false};
  const int32_t* step_actions = nullptr;
  const VecStepBuffers* step_out = nullptr;
  // buffers_persist: the buffers of the previous call, and whether this
  // step may write incrementally into them.
  VecStepBuffers last_out;
  bool incremental = false;

  static bool SameBuffers(const VecStepBuffers& a, const VecStepBuffers& b) {
    return a.obs.data() == b.obs.data() && a.obs.size() == b.obs.size() &&
           a.masks.data() == b.masks.data() &&
           a.masks.size() == b.masks.size() &&
           a.rewards.data() == b.rewards.data() &&
           a.rewards.size() == b.rewards.size();
  }

  explicit Impl(FamilyLayout l) : layout(std::move(l)) {}

  void WriteObsMasks(int b, const VecStepBuffers& out) {
    Instance& in = instances[b];
    const size_t no =
        static_cast<size_t>(layout.max_agents()) * layout.obs_width();
    const size_t nm =
        static_cast<size_t>(layout.max_agents()) * layout.max_actions();
    float* obs = out.obs.data() + b * no;
    uint8_t* masks = out.masks.data() + b * nm;
    if (in.writer != nullptr) {
      if (!incremental) {
        layout.WriteObservationPadding(in.task_index, absl::MakeSpan(obs, no));
      }
      in.writer->WritePaddedObservations(obs, layout.obs_width(),
                                         layout.block_offsets().data());
    } else {
      in.env->WriteObservations(absl::MakeSpan(in.obs));
      if (incremental) {
        layout.CopyNativeObservations(in.task_index, in.obs,
                                      absl::MakeSpan(obs, no));
      } else {
        layout.PadObservations(in.task_index, in.obs, absl::MakeSpan(obs, no));
      }
    }
    if (in.direct_masks) {
      if (!incremental) {
        layout.WriteActionMaskPadding(in.task_index, absl::MakeSpan(masks, nm));
      }
      in.env->WriteActionMasks(absl::MakeSpan(
          masks, static_cast<size_t>(in.num_agents) * in.num_actions));
    } else {
      in.env->WriteActionMasks(absl::MakeSpan(in.masks));
      if (incremental) {
        layout.CopyNativeActionMasks(in.task_index, in.masks,
                                     absl::MakeSpan(masks, nm));
      } else {
        layout.PadActionMasks(in.task_index, in.masks,
                              absl::MakeSpan(masks, nm));
      }
    }
  }

  void ClearStepFields(int b, const VecStepBuffers& out) {
    const int n_max = layout.max_agents();
    std::fill(out.rewards.begin() + b * n_max,
              out.rewards.begin() + (b + 1) * n_max, 0.f);
    out.team_rewards[b] = 0.f;
    out.terminated[b] = 0;
    out.truncated[b] = 0;
  }

  void StepOne(int b, const int32_t* actions, const VecStepBuffers& out) {
    Instance& in = instances[b];
    const int n = in.num_agents, num_actions = in.num_actions;
    const int n_max = layout.max_agents();
    const int32_t* a = actions + static_cast<size_t>(b) * n_max;
    int32_t* act = in.actions.data();
    for (int i = 0; i < n; ++i) {
      act[i] = static_cast<uint32_t>(a[i]) < static_cast<uint32_t>(num_actions)
                   ? a[i]
                   : 0;
    }
    StepResult result;
    float* r = out.rewards.data() + static_cast<size_t>(b) * n_max;
    in.env->Step(in.actions, absl::MakeSpan(r, n), &result);
    if (!incremental) std::fill(r + n, r + n_max, 0.f);
    out.team_rewards[b] = result.team_reward;
    out.terminated[b] = result.terminated ? 1 : 0;
    out.truncated[b] = result.truncated ? 1 : 0;
    in.episode_return += result.team_reward;
    ++in.episode_length;
    if (result.terminated || result.truncated) {
      in.last_info = in.env->episode_info();
      in.last_return = in.episode_return;
      in.last_length = in.episode_length;
      ++in.finished;
      if (config.auto_reset) {
        in.env->Reset();
        in.episode_return = 0.0;
        in.episode_length = 0;
      }
    }
    WriteObsMasks(b, out);
  }

  // Slice boundaries for K threads, balanced by agents (+1 per instance for
  // its fixed costs).
  void PlanSlices(int k) {
    const int n = static_cast<int>(instances.size());
    std::vector<int64_t> prefix(n + 1, 0);
    for (int b = 0; b < n; ++b)
      prefix[b + 1] = prefix[b] + instances[b].num_agents + 1;
    slice_begin.assign(k + 1, n);
    slice_begin[0] = 0;
    int b = 0;
    for (int w = 1; w < k; ++w) {
      const int64_t goal = prefix[n] * w / k;
      while (b < n && prefix[b] < goal) ++b;
      // Every slice keeps at least one instance (k <= n).
      b = std::max(b, slice_begin[w - 1] + 1);
      b = std::min(b, n - (k - w));
      slice_begin[w] = b;
    }
  }

  int NumChunks(int v) const {
    return (slice_begin[v + 1] - slice_begin[v] + chunk - 1) / chunk;
  }

  // Claims a chunk of slice v for generation `gen`, its front one (the
  // owner) or its back one (a thief): the chunk's first instance, or -1 when
  // the slice is used up (or the step is another one).
  int Claim(int v, uint32_t gen, bool from_back) {
    Cursor& c = cursors[v];
    uint64_t cur = c.state.load(std::memory_order_acquire);
    for (;;) {
      if (static_cast<uint32_t>(cur >> 32) != gen) return -1;
      const int front = static_cast<int>((cur >> 16) & 0xffff);
      const int back = static_cast<int>(cur & 0xffff);
      if (front >= back) return -1;
      const uint64_t next = from_back ? cur - 1 : cur + (uint64_t{1} << 16);
      if (c.state.compare_exchange_weak(cur, next, std::memory_order_acq_rel,
                                        std::memory_order_acquire)) {
        return slice_begin[v] + (from_back ? back - 1 : front) * chunk;
      }
    }
  }

  // Thread w's share of step `gen`: its own slice, then the others'. What it
  // stepped is added to `stepped` once, at the end: per chunk, the shared
  // counter's cache line bounced between the cores several times a step.
  void Work(int w, uint32_t gen) {
    const int k = num_slices;
    int mine = 0;
    for (int d = 0; d < k; ++d) {
      const int v = (w + d) % k;
      for (int b; (b = Claim(v, gen, /*from_back=*/d > 0)) >= 0;) {
        // Read only after a successful claim: its acquire orders these after
        // the caller's stores for this step, and the caller cannot start the
        // next step (and overwrite them) before this chunk is counted. A
        // thread that claims nothing in a step must not read them at all.
        const int32_t* actions = step_actions;
        const VecStepBuffers& out = *step_out;
        const int end = std::min(b + chunk, slice_begin[v + 1]);
        for (int i = b; i < end; ++i) StepOne(i, actions, out);
        mine += end - b;
      }
    }
    if (mine == 0) return;
    const int total = static_cast<int>(instances.size());
    if (stepped.fetch_add(mine, std::memory_order_seq_cst) + mine == total &&
        w != 0 && caller_waiting.load(std::memory_order_seq_cst)) {
      { std::lock_guard<std::mutex> lock(mu); }
      done_cv.notify_one();
    }
  }

  // Makes the inputs stored before this call visible to the workers and
  // wakes those that block.
  void Publish() {
    generation.fetch_add(1, std::memory_order_seq_cst);
    if (sleepers.load(std::memory_order_seq_cst) > 0) {
      { std::lock_guard<std::mutex> lock(mu); }
      start_cv.notify_all();
    }
  }

  void WorkerLoop(int w) {
    uint64_t seen = 0;
    for (;;) {
      auto fresh = [&] {
        return generation.load(std::memory_order_acquire) != seen;
      };
      if (!SpinUntil(fresh, spin_budget)) {
        std::unique_lock<std::mutex> lock(mu);
        sleepers.fetch_add(1, std::memory_order_seq_cst);
        start_cv.wait(lock, [&] {
          return generation.load(std::memory_order_seq_cst) != seen;
        });
        sleepers.fetch_sub(1, std::memory_order_relaxed);
      }
      seen = generation.load(std::memory_order_acquire);
      if (stop.load(std::memory_order_acquire)) return;
      Work(w, static_cast<uint32_t>(seen));
    }
  }

  void StepAll() {
    const int total = static_cast<int>(instances.size());
    const uint64_t gen = generation.load(std::memory_order_relaxed) + 1;
    stepped.store(0, std::memory_order_relaxed);
    for (int v = 0; v < num_slices; ++v) {
      cursors[v].state.store(
          (static_cast<uint64_t>(static_cast<uint32_t>(gen)) << 32) |
              static_cast<uint64_t>(NumChunks(v)),
          std::memory_order_release);
    }
    Publish();
    Work(0, static_cast<uint32_t>(gen));
    auto all_done = [&] {
      return stepped.load(std::memory_order_acquire) == total;
    };
    if (SpinUntil(all_done, spin_budget)) return;
    std::unique_lock<std::mutex> lock(mu);
    caller_waiting.store(true, std::memory_order_seq_cst);
    done_cv.wait(
        lock, [&] { return stepped.load(std::memory_order_seq_cst) == total; });
    caller_waiting.store(false, std::memory_order_relaxed);
  }
};

absl::StatusOr<std::unique_ptr<VecEnv>> VecEnv::Create(
    const FamilyLayout& layout, std::vector<const Task*> instance_tasks,
    const VecEnvConfig& config) {
  if (instance_tasks.empty())
    return absl::InvalidArgumentError("VecEnv: no instances");
  if (config.num_threads < 1) {
    return absl::InvalidArgumentError(absl::StrCat(
        "VecEnv: num_threads must be >= 1, got ", config.num_threads));
  }
  std::unique_ptr<VecEnv> vec(new VecEnv());
  vec->impl_ = std::make_unique<Impl>(layout);
  Impl& impl = *vec->impl_;
  impl.config = config;
  impl.instances.resize(instance_tasks.size());
  for (size_t b = 0; b < instance_tasks.size(); ++b) {
    const Task* t = instance_tasks[b];
    const int idx = t == nullptr ? -1 : impl.layout.IndexOf(t);
    if (idx < 0) {
      return absl::InvalidArgumentError(absl::StrCat(
          "VecEnv: task of instance ", b, " (", t == nullptr ? "null" : t->name,
          ") is not in the family layout"));
    }
    if (!t->make_env) {
      return absl::InvalidArgumentError(
          absl::StrCat("VecEnv: task ", t->name, " has no make_env"));
    }
    Instance& in = impl.instances[b];
    in.task = t;
    in.task_index = idx;
    in.env = t->make_env(config.seed, config.first_instance + b);
    if (in.env == nullptr) {
      return absl::InternalError(
          absl::StrCat("VecEnv: make_env failed for ", t->name));
    }
    const EnvSpec& spec = in.env->spec();
    in.num_agents = spec.num_agents;
    in.num_actions = spec.num_actions;
    in.writer = dynamic_cast<const PaddedObservationWriter*>(in.env.get());
    in.direct_masks = spec.num_actions == impl.layout.max_actions();
    if (in.writer == nullptr)
      in.obs.resize(static_cast<size_t>(spec.num_agents) * spec.obs_dim);
    if (!in.direct_masks) {
      in.masks.resize(static_cast<size_t>(spec.num_agents) * spec.num_actions);
    }
    in.actions.resize(spec.num_agents);
  }
  const int k = std::min<int>(config.num_threads,
                              static_cast<int>(instance_tasks.size()));
  impl.num_slices = k;
  impl.PlanSlices(k);
  impl.chunk =
      std::clamp(static_cast<int>(instance_tasks.size()) / (8 * k), 1, 16);
  // A cursor counts chunks in 16 bits.
  for (int v = 0; v < k; ++v) {
    const int len = impl.slice_begin[v + 1] - impl.slice_begin[v];
    impl.chunk = std::max(impl.chunk,
                          (len + kMaxChunksPerSlice - 1) / kMaxChunksPerSlice);
  }
  impl.cursors = std::make_unique<Cursor[]>(k);
  impl.spin_budget =
      std::chrono::microseconds(std::max(0, config.spin_microseconds));
  impl.workers.reserve(k - 1);
  for (int w = 1; w < k; ++w) {
    impl.workers.emplace_back([&impl, w] { impl.WorkerLoop(w); });
  }
  return vec;
}

VecEnv::~VecEnv() {
  if (impl_ == nullptr) return;
  impl_->stop.store(true, std::memory_order_release);
  impl_->Publish();
  for (std::thread& t : impl_->workers) t.join();
}

int VecEnv::batch_size() const {
  return static_cast<int>(impl_->instances.size());
}
const FamilyLayout& VecEnv::layout() const { return impl_->layout; }
const Task& VecEnv::task(int b) const { return *impl_->instances[b].task; }
Env& VecEnv::env(int b) { return *impl_->instances[b].env; }
const Env& VecEnv::env(int b) const { return *impl_->instances[b].env; }

void VecEnv::ResetAll(const VecStepBuffers& out) {
  impl_->incremental = false;
  impl_->last_out = out;
  for (int b = 0; b < batch_size(); ++b) {
    Instance& in = impl_->instances[b];
    in.env->Seed(impl_->config.seed, impl_->config.first_instance + b);
    in.env->Reset();
    in.episode_return = 0.0;
    in.episode_length = 0;
    in.last_return = 0.0;
    in.last_length = 0;
    in.finished = 0;
    in.last_info = EpisodeInfo();
    impl_->ClearStepFields(b, out);
    impl_->WriteObsMasks(b, out);
  }
}

void VecEnv::ResetInstance(int b, const VecStepBuffers& out) {
  // Writes instance b's whole slice, so the other instances' padding in
  // `out` is only known to be intact if these are the previous buffers.
  impl_->incremental = false;
  if (!Impl::SameBuffers(out, impl_->last_out)) {
    impl_->last_out = VecStepBuffers();  // next Step writes everything
  }
  Instance& in = impl_->instances[b];
  in.env->Reset();
  in.episode_return = 0.0;
  in.episode_length = 0;
  impl_->ClearStepFields(b, out);
  impl_->WriteObsMasks(b, out);
}

void VecEnv::Step(absl::Span<const int32_t> actions,
                  const VecStepBuffers& out) {
  Impl& impl = *impl_;
  const int k = impl.num_slices;
  impl.step_actions = actions.data();
  impl.step_out = &out;
  impl.incremental =
      impl.config.buffers_persist && Impl::SameBuffers(out, impl.last_out);
  impl.last_out = out;
  if (k == 1) {
    for (int b = 0; b < batch_size(); ++b) impl.StepOne(b, actions.data(), out);
    return;
  }
  impl.StepAll();
}

EpisodeInfo VecEnv::last_episode_info(int b) const {
  return impl_->instances[b].last_info;
}
double VecEnv::last_episode_return(int b) const {
  return impl_->instances[b].last_return;
}
int VecEnv::last_episode_length(int b) const {
  return impl_->instances[b].last_length;
}
int64_t VecEnv::episodes_finished(int b) const {
  return impl_->instances[b].finished;
}

}  // namespace mtmarl::envs
