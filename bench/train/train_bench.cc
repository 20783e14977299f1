// train_bench: wall time of one training update (loss, backward, clip, Adam,
// Polyak) of the Sable model per embed size, on synthetic batches of the
// paper's shape (B = 480 sequences, T = 20 steps). CPU always; CUDA too when
// LibTorch sees a GPU (--device all).
//
// Roofline: the bench first measures this machine's float32 GEMM rate with
// the model's dominant shape ([B·T·N, D] x [D, D], same torch threads), then
// reports each update's achieved FLOP/s and its share of that rate. The
// update's FLOPs are counted from the operations it executes
// (docs/performance.md, 'How the FLOPs are counted'): 6 · W · tokens for the
// matrix weights W of the Linear layers that run (the zero-initialised
// SwiGLU blocks are skipped and W_act is a row lookup, so neither counts),
// plus, per retention (3) and token, 12 · C · D (C: the chunk length in
// tokens) and 12 · (D / H) · D more when a window spans several chunks (the
// carried state). Norms, softmax and Adam are not counted, so the share is a
// lower bound. Column `params` counts every parameter, `exec_params` those
// of the modules that run (both are asserted equal to the Python peer's by
// bench/summarize.py).
//
// --threads N sets LibTorch's intra-op and inter-op thread counts (default
// 0: LibTorch's own default); the peer takes the same flag. --profile FILE
// records the timed updates of the last row with LibTorch's profiler (a
// Chrome trace; the times then include the profiler's overhead).
//
// Packed vs padded execution (train.execution, docs/models.md 'Training'):
// --real-agents 2,4,8 splits the batch evenly into tasks with that many real
// agents each, padded to --agents slots with pads interleaved (one fixed
// permutation of the slots, as the sampler's shuffle), and --execution
// packed,padded times both on that batch (the last column). Without
// --real-agents every slot is a real agent and the two modes are the same
// computation.
//
//   train_bench [--embed 64,128,512] [--algo oryx|cql|bc] [--agents 4]
//               [--obs 70] [--actions 5] [--batch 480] [--seq 20]
//               [--updates 3] [--warmup 1] [--device all|cpu|cuda]
//               [--real-agents 2,4,8] [--execution packed,padded]
//               [--threads 0] [--profile trace.json]
#include <torch/csrc/autograd/profiler_legacy.h>
#include <torch/torch.h>

#include <CLI/CLI.hpp>
#include <chrono>
#include <cstdio>
#include <map>
#include <optional>
#include <thread>

#include "absl/strings/str_split.h"
#include "common/rng.h"
#include "worker/model/sable.h"
#include "worker/runtime/allocator.h"
#include "worker/train/trainer.h"

namespace {

using mtmarl::train::BatchSource;

// One random (but valid) batch, returned every time. `real` empty: every
// slot is a real agent; else the sequences are split evenly into tasks with
// real[k] real agents, spread over the n slots by one fixed permutation.
class FixedBatch : public BatchSource {
 public:
  FixedBatch(int b, int t, int n, int o, int a, const std::vector<int>& real) {
    mtmarl::Rng rng(1);
    batch_.Resize(b, t, n, o, a);
    std::vector<int> perm(n);
    for (int k = 0; k < n; ++k) perm[k] = k;
    for (int i = n - 1; i > 0; --i)
      std::swap(perm[i], perm[rng.Below(static_cast<uint64_t>(i + 1))]);
    for (int s = 0; s < b; ++s) {
      const int task = real.empty() ? 0 : s * static_cast<int>(real.size()) / b;
      batch_.task_index[s] = task;
      batch_.num_valid_agents[s] = real.empty() ? n : real[task];
    }
    for (size_t j = 0; j < batch_.actions.size(); ++j) {
      const int s = static_cast<int>(j / (static_cast<size_t>(t) * n));
      const bool is_real = perm[j % n] < batch_.num_valid_agents[s];
      for (int f = 0; f < o; ++f)
        batch_.obs[j * o + f] = is_real ? rng.UniformFloat(-1, 1) : 0.f;
      batch_.actions[j] = is_real ? static_cast<int32_t>(rng.Below(a)) : 0;
      batch_.rewards[j] = is_real ? rng.UniformFloat(0, 1) : 0.f;
      batch_.agent_mask[j] = is_real;
      for (int k = 0; k < a; ++k) batch_.legal[j * a + k] = is_real || k == 0;
    }
    for (size_t j = 0; j < batch_.terminated.size(); ++j) {
      batch_.terminated[j] = rng.Bernoulli(0.02);
    }
  }
  int task_of(int s) const { return batch_.task_index[s]; }
  absl::Status Next(mtmarl::data::Batch* out) override {
    *out = batch_;
    return absl::OkStatus();
  }

 private:
  mtmarl::data::Batch batch_;
};

// GFLOP/s of a float32 [m, k] x [k, n] matmul on `device` (best of reps).
double MeasureGemmGflops(int64_t m, int64_t k, int64_t n,
                         const std::string& device, int reps = 5) {
  torch::NoGradGuard no_grad;
  const auto opts = torch::TensorOptions().device(device);
  const torch::Tensor a = torch::randn({m, k}, opts);
  const torch::Tensor b = torch::randn({k, n}, opts);
  torch::Tensor c = torch::mm(a, b);  // warm-up
  double best = 1e30;
  for (int i = 0; i < reps; ++i) {
    if (device == "cuda") torch::cuda::synchronize();
    const auto t0 = std::chrono::steady_clock::now();
    torch::mm_out(c, a, b);
    if (device == "cuda") torch::cuda::synchronize();
    best = std::min(best, std::chrono::duration<double>(
                              std::chrono::steady_clock::now() - t0)
                              .count());
  }
  return 2.0 * m * k * n / best / 1e9;
}

// Parameters of the modules that never run: the zero-initialised SwiGLU
// blocks (SableNetImpl::Ffn skips them).
int64_t SkippedParameters(mtmarl::model::SableNetImpl& model,
                          bool ffn_zero_init) {
  int64_t skipped = 0;
  if (!ffn_zero_init) return 0;
  for (const auto& p : model.named_parameters()) {
    if (p.key().find(".ffn.") != std::string::npos)
      skipped += p.value().numel();
  }
  return skipped;
}

// FLOPs of one update from the operations it executes (see the header).
double UpdateFlops(mtmarl::model::SableNetImpl& model, bool ffn_zero_init,
                   int64_t heads, int64_t batch, int64_t seq, int64_t agents,
                   int64_t embed) {
  double matrix_weights = 0;
  for (const auto& p : model.named_parameters()) {
    const std::string& name = p.key();
    if (p.value().dim() < 2) continue;
    if (ffn_zero_init && name.find(".ffn.") != std::string::npos) continue;
    if (name.rfind("act_proj.", 0) == 0) continue;  // embedding lookup
    matrix_weights += static_cast<double>(p.value().numel());
  }
  const double tokens = static_cast<double>(batch) * seq * agents;
  const int64_t chunk_steps = model.ChunkSteps(seq, agents);
  const double chunk_tokens = static_cast<double>(chunk_steps) * agents;
  double per_token = 12.0 * chunk_tokens * embed;
  if (chunk_steps < seq) per_token += 12.0 * (embed / heads) * embed;
  return 6.0 * matrix_weights * tokens + 3.0 * per_token * tokens;
}

}  // namespace

int main(int argc, char** argv) {
  // Keep LibTorch's large blocks in the heap (worker/runtime/allocator.h).
  if (absl::Status s = mtmarl::ConfigureAllocator(); !s.ok())
    std::fprintf(stderr, "warning: %s\n", s.ToString().c_str());
  CLI::App app{"train_bench: Sable update time"};
  std::string embeds = "64,128,512", algo = "oryx", device = "all";
  std::string real_agents, executions = "packed", profile;
  int agents = 4, obs = 70, actions = 5, batch = 480, seq = 20, updates = 3,
      warmup = 1, threads = 0;
  app.add_option("--embed", embeds);
  app.add_option("--algo", algo);
  app.add_option("--agents", agents);
  app.add_option("--obs", obs);
  app.add_option("--actions", actions);
  app.add_option("--batch", batch);
  app.add_option("--seq", seq);
  app.add_option("--updates", updates);
  app.add_option("--warmup", warmup);
  app.add_option("--device", device, "all | cpu | cuda");
  app.add_option("--real-agents", real_agents,
                 "tasks' real agent counts, e.g. 2,4,8 (default: all real)");
  app.add_option("--execution", executions,
                 "packed and/or padded, e.g. "
                 "packed,padded (train.execution)");
  app.add_option("--threads", threads,
                 "LibTorch intra- and inter-op threads (0: LibTorch's "
                 "default)");
  app.add_option("--profile", profile,
                 "write a LibTorch profiler trace of the last row's timed "
                 "updates to this file");
  CLI11_PARSE(app, argc, argv);
  if (threads < 0) {
    std::fprintf(stderr, "--threads must be >= 0\n");
    return 2;
  }
  if (threads > 0) {
    // Before any parallel work: inter-op threads can be set only once.
    torch::set_num_threads(threads);
    torch::set_num_interop_threads(threads);
  }
  auto kind = mtmarl::algos::ParseAlgorithm(algo);
  if (!kind.ok()) {
    std::fprintf(stderr, "%s\n", std::string(kind.status().message()).c_str());
    return 2;
  }
  std::vector<std::string> devices;
  if (device == "all" || device == "cpu") devices.push_back("cpu");
  if ((device == "all" && torch::cuda::is_available()) || device == "cuda") {
    devices.push_back("cuda");
  }
  std::printf(
      "# train_bench: LibTorch %s, %u hw threads, torch threads %d, interop "
      "threads %d, algo %s\n",
      TORCH_VERSION, std::thread::hardware_concurrency(),
      torch::get_num_threads(), torch::get_num_interop_threads(), algo.c_str());
  std::printf("# B=%d T=%d N=%d O=%d A=%d, %s, H=4, L=1\n", batch, seq, agents,
              obs, actions,
              *kind == mtmarl::algos::AlgorithmKind::kBc
                  ? "no Q head (BC)"
                  : "HL-Gauss Q head (51 bins)");
  std::vector<int> real;
  for (absl::string_view r :
       absl::StrSplit(real_agents, ',', absl::SkipEmpty())) {
    real.push_back(std::stoi(std::string(r)));
    if (real.back() < 1 || real.back() > agents) {
      std::fprintf(stderr, "--real-agents: each count must be in [1, %d]\n",
                   agents);
      return 2;
    }
  }
  if (static_cast<int>(real.size()) > batch) {
    std::fprintf(stderr, "--real-agents: more tasks than sequences\n");
    return 2;
  }
  std::vector<std::string> modes =
      absl::StrSplit(executions, ',', absl::SkipEmpty());
  for (const std::string& m : modes) {
    if (m != "packed" && m != "padded") {
      std::fprintf(stderr, "--execution: '%s' is not packed or padded\n",
                   m.c_str());
      return 2;
    }
  }
  if (!real.empty()) {
    std::printf("# real agents per task: %s (padded to N=%d)\n",
                real_agents.c_str(), agents);
  }
  FixedBatch source(batch, seq, agents, obs, actions, real);
  std::map<std::pair<std::string, int>, double> gemm;  // (device, D) -> GF/s
  for (const std::string& dev : devices) {
    for (absl::string_view e : absl::StrSplit(embeds, ',')) {
      const int d = std::stoi(std::string(e));
      gemm[{dev, d}] = MeasureGemmGflops(
          static_cast<int64_t>(batch) * seq * agents, d, d, dev);
      std::printf("# gemm %s [%d, %d] x [%d, %d] float32: %.1f GFLOP/s\n",
                  dev.c_str(), batch * seq * agents, d, d, d, gemm[{dev, d}]);
    }
  }
  std::printf("%-6s %6s %12s %12s %12s %10s %8s %9s %12s\n", "device", "embed",
              "params", "ms/update", "updates/s", "GFLOP/s", "of_gemm",
              "execution", "exec_params");
  for (const std::string& dev : devices) {
    for (absl::string_view e : absl::StrSplit(embeds, ',')) {
      for (const std::string& mode : modes) {
        mtmarl::train::TrainerOptions o;
        o.model.obs_width = obs;
        o.model.num_actions = actions;
        o.model.embed_dim = std::stoi(std::string(e));
        o.model.q_head = *kind == mtmarl::algos::AlgorithmKind::kBc
                             ? mtmarl::model::QHeadKind::kNone
                             : mtmarl::model::QHeadKind::kHlGauss;
        o.algorithm.kind = *kind;
        o.train.device = dev;
        o.train.batch_size = batch;
        o.train.seq_len = seq;
        o.train.execution = mode;
        auto trainer = mtmarl::train::Trainer::Create(o, &source);
        if (!trainer.ok()) {
          std::fprintf(stderr, "%s\n", trainer.status().ToString().c_str());
          return 1;
        }
        for (int i = 0; i < warmup; ++i) {
          if (auto s = (*trainer)->Step(); !s.ok()) {
            std::fprintf(stderr, "%s\n", s.ToString().c_str());
            return 1;
          }
        }
        if (dev == "cuda") torch::cuda::synchronize();
        std::optional<torch::autograd::profiler::RecordProfile> trace;
        if (!profile.empty()) trace.emplace(profile);  // the last row's wins
        const auto t0 = std::chrono::steady_clock::now();
        for (int i = 0; i < updates; ++i) {
          if (auto s = (*trainer)->Step(); !s.ok()) {
            std::fprintf(stderr, "%s\n", s.ToString().c_str());
            return 1;
          }
        }
        if (dev == "cuda") torch::cuda::synchronize();
        const double secs =
            std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
                .count();
        trace.reset();
        // The FLOPs the update computes: packed, each task's sequences at its
        // own agent count; padded, every sequence at N.
        auto& model = (*trainer)->model();
        const bool zero_ffn = o.model.ffn_zero_init;
        double flops = 0;
        if (real.empty() || mode == "padded") {
          flops = UpdateFlops(model, zero_ffn, o.model.heads, batch, seq,
                              agents, o.model.embed_dim);
        } else {
          std::vector<int64_t> per_task(real.size());
          for (int s = 0; s < batch; ++s) ++per_task[source.task_of(s)];
          for (size_t k = 0; k < real.size(); ++k) {
            flops += UpdateFlops(model, zero_ffn, o.model.heads, per_task[k],
                                 seq, real[k], o.model.embed_dim);
          }
        }
        const double gflops = flops * updates / secs / 1e9;
        const int64_t params = model.NumParameters();
        std::printf(
            "%-6s %6d %12lld %12.1f %12.3f %10.1f %7.1f%% %9s %12lld\n",
            dev.c_str(), o.model.embed_dim, static_cast<long long>(params),
            1000.0 * secs / updates, updates / secs, gflops,
            100.0 * gflops / gemm[{dev, o.model.embed_dim}], mode.c_str(),
            static_cast<long long>(params -
                                   SkippedParameters(model, zero_ffn)));
        std::fflush(stdout);
      }
    }
  }
  return 0;
}
