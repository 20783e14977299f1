// train_bench: wall time of one training update (loss, backward, clip, Adam,
// Polyak) of the Sable model per embed size, on synthetic batches of the
// paper's shape (B = 480 sequences, T = 20 steps). CPU always; CUDA too when
// LibTorch sees a GPU (--device all).
//
//   train_bench [--embed 64,128,512] [--algo oryx|cql|bc] [--agents 4]
//               [--obs 70] [--actions 5] [--batch 480] [--seq 20]
//               [--updates 3] [--warmup 1] [--device all|cpu|cuda]
#include <torch/torch.h>

#include <CLI/CLI.hpp>
#include <chrono>
#include <cstdio>
#include <thread>

#include "absl/strings/str_split.h"
#include "envs/common/rng.h"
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

}  // namespace

int main(int argc, char** argv) {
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
  std::printf("%-6s %6s %12s %12s %12s\n", "device", "embed", "params",
              "ms/update", "updates/s");
  FixedBatch source(batch, seq, agents, obs, actions);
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
      std::printf("%-6s %6d %12lld %12.1f %12.3f\n", dev.c_str(),
                  o.model.embed_dim,
                  static_cast<long long>((*trainer)->model().NumParameters()),
                  1000.0 * secs / updates, updates / secs);
      std::fflush(stdout);
    }
  }
  return 0;
}
