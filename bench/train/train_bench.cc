// train_bench: wall time of one training update (loss, backward, clip, Adam,
// Polyak) of the Sable model per embed size, on synthetic batches of the
// paper's shape (B = 480 sequences, T = 20 steps). CPU always; CUDA too when
// LibTorch sees a GPU (--device all).
//
// Roofline: the bench first measures this machine's float32 GEMM rate with
// the model's dominant shape ([B·T·N, D] x [D, D], same torch threads), then
// reports each update's achieved FLOP/s and its share of that rate. The
// update's FLOPs are estimated as 6 · (matrix weights) · tokens (forward +
// backward of every Linear) plus 3 retentions × 12 · C · D per token (C: the
// chunk length in tokens); norms, softmax and Adam are not counted, so the
// share is a lower bound.
//
//   train_bench [--embed 64,128,512] [--algo oryx|cql|bc] [--agents 4]
//               [--obs 70] [--actions 5] [--batch 480] [--seq 20]
//               [--updates 3] [--warmup 1] [--device all|cpu|cuda]
#include <torch/torch.h>

#include <CLI/CLI.hpp>
#include <chrono>
#include <cstdio>
#include <map>
#include <thread>

#include "absl/strings/str_split.h"
#include "worker/runtime/allocator.h"
#include "common/rng.h"
#include "worker/model/sable.h"
#include "worker/train/trainer.h"

namespace {

using mtmarl::train::BatchSource;

// One random (but valid) batch, returned every time.
class FixedBatch : public BatchSource {
 public:
  FixedBatch(int b, int t, int n, int o, int a) {
    mtmarl::Rng rng(1);
    batch_.Resize(b, t, n, o, a);
    for (auto& x : batch_.obs) x = rng.UniformFloat(-1, 1);
    for (size_t j = 0; j < batch_.actions.size(); ++j) {
      batch_.actions[j] = static_cast<int32_t>(rng.Below(a));
      batch_.rewards[j] = rng.UniformFloat(0, 1);
      batch_.agent_mask[j] = 1;
      for (int k = 0; k < a; ++k) batch_.legal[j * a + k] = 1;
    }
    for (size_t j = 0; j < batch_.terminated.size(); ++j) {
      batch_.terminated[j] = rng.Bernoulli(0.02);
    }
  }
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

// Estimated FLOPs of one update (see the header comment).
double UpdateFlops(mtmarl::model::SableNetImpl& model, int64_t batch,
                   int64_t seq, int64_t agents, int64_t embed) {
  double matrix_weights = 0;
  for (const auto& p : model.parameters()) {
    if (p.dim() >= 2) matrix_weights += static_cast<double>(p.numel());
  }
  const double tokens = static_cast<double>(batch) * seq * agents;
  const double chunk_tokens =
      static_cast<double>(model.ChunkSteps(seq, agents)) * agents;
  return 6.0 * matrix_weights * tokens +
         3.0 * 12.0 * chunk_tokens * embed * tokens;
}

}  // namespace

int main(int argc, char** argv) {
  // Keep LibTorch's large blocks in the heap (worker/runtime/allocator.h).
  if (absl::Status s = mtmarl::ConfigureAllocator(); !s.ok())
    std::fprintf(stderr, "warning: %s\n", s.ToString().c_str());
  CLI::App app{"train_bench: Sable update time"};
  std::string embeds = "64,128,512", algo = "oryx", device = "all";
  int agents = 4, obs = 70, actions = 5, batch = 480, seq = 20, updates = 3,
      warmup = 1;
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
  CLI11_PARSE(app, argc, argv);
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
      "# train_bench: LibTorch %s, %u hw threads, torch threads %d, algo %s\n",
      TORCH_VERSION, std::thread::hardware_concurrency(),
      torch::get_num_threads(), algo.c_str());
  std::printf(
      "# B=%d T=%d N=%d O=%d A=%d, HL-Gauss Q head (51 bins), H=4, L=1\n",
      batch, seq, agents, obs, actions);
  FixedBatch source(batch, seq, agents, obs, actions);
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
  std::printf("%-6s %6s %12s %12s %12s %10s %8s\n", "device", "embed", "params",
              "ms/update", "updates/s", "GFLOP/s", "of_gemm");
  for (const std::string& dev : devices) {
    for (absl::string_view e : absl::StrSplit(embeds, ',')) {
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
      const double gflops = UpdateFlops((*trainer)->model(), batch, seq, agents,
                                        o.model.embed_dim) *
                            updates / secs / 1e9;
      std::printf("%-6s %6d %12lld %12.1f %12.3f %10.1f %7.1f%%\n", dev.c_str(),
                  o.model.embed_dim,
                  static_cast<long long>((*trainer)->model().NumParameters()),
                  1000.0 * secs / updates, updates / secs, gflops,
                  100.0 * gflops / gemm[{dev, o.model.embed_dim}]);
      std::fflush(stdout);
    }
  }
  return 0;
}
