#include "worker/train/trainer.h"

#include <torch/torch.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <map>

#include "absl/strings/str_cat.h"
#include "common/file_util.h"
#include "common/logging.h"
#include "common/rng.h"
#include "common/status_macros.h"
#include "worker/algos/algorithm.h"
#include "worker/model/device.h"
#include "worker/model/sable.h"

namespace mtmarl::train {

namespace {

absl::Status TorchError(const std::exception& e, const char* what) {
  const auto* c10e = dynamic_cast<const c10::Error*>(&e);
  return absl::InternalError(absl::StrCat(
      what,
      ": LibTorch error: ", c10e ? c10e->what_without_backtrace() : e.what()));
}

}  // namespace

struct Trainer::Impl {
  TrainerOptions options;
  BatchSource* source = nullptr;
  torch::Device device{torch::kCPU};
  model::SableNet online{nullptr}, target{nullptr};
  std::unique_ptr<algos::Algorithm> algorithm;
  std::vector<std::pair<std::string, torch::Tensor>> params;  // online
  std::vector<torch::Tensor> target_params;
  std::vector<torch::Tensor> adam_m, adam_v;
  int64_t adam_step = 0;
  int64_t step = 0;
  double best_score = -std::numeric_limits<double>::infinity();
  int64_t best_step = -1;
  Rng perm_rng;
  bool packed = true;  // train.execution resolved (UsesPackedExecution)
  data::Batch batch;
  std::string last_checkpoint;

  absl::Status DoStep(Metrics* metrics) {
    RETURN_IF_ERROR(source->Next(&batch));
    ASSIGN_OR_RETURN(algos::LossBatch lb, algos::MakeLossBatch(batch, device));
    if (lb.obs.size(3) != options.model.obs_width ||
        lb.legal.size(3) != options.model.num_actions) {
      return absl::InvalidArgumentError(absl::StrCat(
          "batch has obs width ", lb.obs.size(3), " and ", lb.legal.size(3),
          " actions; the model expects ", options.model.obs_width, " and ",
          options.model.num_actions));
    }
    if (options.permute_in_trainer) {
      algos::PermuteAgents(options.algorithm.permutation, perm_rng, &lb);
    }
    // Packed: each task at its own agent count (docs/models.md, 'Training');
    // the same losses and gradients as the padded batch up to summation
    // order.
    std::vector<algos::LossBatch> parts =
        packed ? algos::PackByTask(lb) : std::vector<algos::LossBatch>{lb};
    online->zero_grad();
    algos::LossResult r = algorithm->LossOfParts(
        *online, target.is_empty() ? nullptr : target.get(), parts);
    r.loss.backward();
    std::vector<torch::Tensor> sq;
    for (auto& [name, p] : params) {
      if (p.grad().defined()) sq.push_back(p.grad().square().sum());
    }
    auto grad_norm = torch::stack(sq).sum().sqrt();
    std::vector<torch::Tensor> scalars = {r.loss.detach(), grad_norm};
    for (auto& [name, t] : r.metrics)
      scalars.push_back(t.to(torch::kFloat32).reshape({}));
    auto host = torch::stack(scalars).to(torch::kCPU, torch::kFloat64);
    const double* h = host.data_ptr<double>();
    const double loss = h[0], gnorm = h[1];
    if (!std::isfinite(loss) || !std::isfinite(gnorm)) {
      std::string detail;
      for (size_t i = 0; i < r.metrics.size(); ++i) {
        absl::StrAppend(&detail, " ", r.metrics[i].first, "=", h[2 + i]);
      }
      return absl::FailedPreconditionError(absl::StrCat(
          "non-finite ", std::isfinite(loss) ? "gradient norm" : "loss",
          " at update ", step + 1, " (",
          algos::AlgorithmName(options.algorithm.kind), ": loss=", loss,
          " grad_norm=", gnorm, detail,
          "); update not applied; last good checkpoint: ",
          last_checkpoint.empty() ? "(none written yet)" : last_checkpoint));
    }
    torch::NoGradGuard no_grad;
    const auto& tc = options.train;
    // Clip by global norm (optax: scale only when norm > max).
    const double scale =
        gnorm > tc.max_grad_norm ? tc.max_grad_norm / gnorm : 1.0;
    ++adam_step;
    const double bc1 = 1.0 - std::pow(tc.adam_beta1, adam_step);
    const double bc2 = 1.0 - std::pow(tc.adam_beta2, adam_step);
    for (size_t i = 0; i < params.size(); ++i) {
      auto& p = params[i].second;
      if (!p.grad().defined()) continue;
      auto g = scale == 1.0 ? p.grad() : p.grad() * scale;
      adam_m[i].mul_(tc.adam_beta1).add_(g, 1.0 - tc.adam_beta1);
      adam_v[i].mul_(tc.adam_beta2).addcmul_(g, g, 1.0 - tc.adam_beta2);
      auto denom = (adam_v[i] / bc2).sqrt_().add_(tc.adam_eps);
      p.addcdiv_(adam_m[i], denom, -tc.lr / bc1);
    }
    if (!target.is_empty()) {
      const double tau = options.algorithm.tau;
      for (size_t i = 0; i < params.size(); ++i) {
        target_params[i].mul_(1.0 - tau).add_(params[i].second, tau);
      }
    }
    ++step;
    if (metrics != nullptr) {
      metrics->clear();
      metrics->emplace_back("loss", loss);
      metrics->emplace_back("grad_norm", gnorm);
      for (size_t i = 0; i < r.metrics.size(); ++i) {
        metrics->emplace_back(r.metrics[i].first, h[2 + i]);
      }
    }
    return absl::OkStatus();
  }

  absl::Status Save(const std::string& path) {
    checkpoint::CheckpointInfo info;
    info.model = options.model;
    info.algorithm = options.algorithm;
    info.train = options.train;
    info.meta = options.meta;
    info.step = step;
    info.best_step = best_step;
    info.best_score = best_score;
    checkpoint::ResumeState resume;
    resume.adam_step = adam_step;
    resume.perm_rng = perm_rng.SerializeState();
    resume.source_state = source ? source->SaveState() : "";
    checkpoint::CheckpointWriter writer(info, resume);
    writer.AddModule("model/", *online);
    if (!target.is_empty()) writer.AddModule("target/", *target);
    for (size_t i = 0; i < params.size(); ++i) {
      writer.AddAdamMoments(params[i].first, adam_m[i], adam_v[i]);
    }
    return writer.Write(path);
  }

  absl::Status Load(const std::string& path) {
    ASSIGN_OR_RETURN(std::unique_ptr<checkpoint::CheckpointReader> reader,
                     checkpoint::CheckpointReader::Open(path));
    const checkpoint::CheckpointInfo& info = reader->info();
    if (info.algorithm.kind != options.algorithm.kind) {
      return absl::InvalidArgumentError(absl::StrCat(
          path, ": checkpoint was trained with ",
          algos::AlgorithmName(info.algorithm.kind), ", this trainer runs ",
          algos::AlgorithmName(options.algorithm.kind)));
    }
    RETURN_IF_ERROR(reader->LoadModule("model/", *online));
    if (!target.is_empty())
      RETURN_IF_ERROR(reader->LoadModule("target/", *target));
    for (size_t i = 0; i < params.size(); ++i) {
      RETURN_IF_ERROR(
          reader->LoadAdamMoments(params[i].first, adam_m[i], adam_v[i]));
    }
    ASSIGN_OR_RETURN(checkpoint::ResumeState resume, reader->resume_state());
    step = info.step;
    adam_step = resume.adam_step;
    best_score = info.best_score;
    best_step = info.best_step;
    RETURN_IF_ERROR(perm_rng.RestoreState(resume.perm_rng));
    if (source != nullptr) {
      RETURN_IF_ERROR(source->RestoreState(resume.source_state));
    }
    last_checkpoint = path;
    return absl::OkStatus();
  }
};

Trainer::Trainer() : impl_(std::make_unique<Impl>()) {}
Trainer::~Trainer() = default;

absl::StatusOr<std::unique_ptr<Trainer>> Trainer::Create(
    const TrainerOptions& options, BatchSource* source) {
  RETURN_IF_ERROR(model::ValidateModelConfig(options.model));
  ASSIGN_OR_RETURN(std::string device,
                   model::ResolveDevice(options.train.device));
  std::unique_ptr<Trainer> t(new Trainer());
  Impl& im = *t->impl_;
  im.options = options;
  im.source = source;
  im.packed =
      UsesPackedExecution(options.train, options.model.zero_token_after_pad);
  ASSIGN_OR_RETURN(im.algorithm,
                   algos::MakeAlgorithm(options.algorithm, options.model));
  try {
    if (options.train.torch_threads > 0)
      torch::set_num_threads(options.train.torch_threads);
    im.device = torch::Device(device);
    im.online = model::SableNet(options.model);
    im.online->Initialize(options.train.seed);
    im.online->to(im.device);
    for (const auto& p : im.online->named_parameters()) {
      im.params.emplace_back(p.key(), p.value());
      im.adam_m.push_back(torch::zeros_like(p.value()));
      im.adam_v.push_back(torch::zeros_like(p.value()));
    }
    if (im.algorithm->needs_target()) {
      im.target = model::SableNet(options.model);
      im.target->to(im.device);
      torch::NoGradGuard no_grad;
      for (const auto& p : im.target->named_parameters()) {
        p.value().copy_(im.online->named_parameters()[p.key()]);
        p.value().set_requires_grad(false);
        im.target_params.push_back(p.value());
      }
    }
    im.perm_rng.Seed(options.train.seed, /*stream=*/0x9e77);
  } catch (const std::exception& e) {
    return TorchError(e, "creating the trainer");
  }
  if (!options.out_dir.empty()) RETURN_IF_ERROR(MakeDirs(options.out_dir));
  return t;
}

absl::Status Trainer::Step(Metrics* metrics) {
  try {
    return impl_->DoStep(metrics);
  } catch (const std::exception& e) {
    return TorchError(e, absl::StrCat("update ", impl_->step + 1).c_str());
  }
}

absl::Status Trainer::SaveCheckpoint(const std::string& path) {
  try {
    RETURN_IF_ERROR(impl_->Save(path));
    impl_->last_checkpoint = path;
    return absl::OkStatus();
  } catch (const std::exception& e) {
    return TorchError(e, "saving a checkpoint");
  }
}

absl::Status Trainer::LoadCheckpoint(const std::string& path) {
  try {
    return impl_->Load(path);
  } catch (const std::exception& e) {
    return TorchError(e, "loading a checkpoint");
  }
}

absl::StatusOr<TrainResult> Trainer::Run(const StopToken& stop,
                                         const MetricsCallback& on_metrics,
                                         const EvalFunction& eval) {
  Impl& im = *impl_;
  const TrainConfig& tc = im.options.train;
  const std::string latest = im.options.out_dir.empty()
                                 ? ""
                                 : im.options.out_dir + "/" + kLatestCheckpoint;
  const std::string best = im.options.out_dir.empty()
                               ? ""
                               : im.options.out_dir + "/" + kBestCheckpoint;
  using Clock = std::chrono::steady_clock;
  const auto start = Clock::now();
  auto window_start = start;
  int64_t window_steps = 0;
  TrainResult result;
  Metrics metrics;
  while (im.step < tc.updates && !stop.stop_requested()) {
    absl::Status s = Step(&metrics);
    if (!s.ok()) return s;
    ++window_steps;
    if (im.step % tc.log_every == 0 || im.step == tc.updates) {
      const auto now = Clock::now();
      const double secs =
          std::chrono::duration<double>(now - window_start).count();
      metrics.emplace_back("updates_per_s",
                           secs > 0 ? window_steps / secs : 0.0);
      if (on_metrics) on_metrics(im.step, metrics);
      window_start = now;
      window_steps = 0;
    }
    result.last_metrics = metrics;
    if (eval && tc.eval_every > 0 &&
        (im.step % tc.eval_every == 0 || im.step == tc.updates)) {
      Metrics eval_metrics;
      absl::StatusOr<double> score;
      try {
        torch::NoGradGuard no_grad;
        score = eval(*im.online, im.step, &eval_metrics);
      } catch (const std::exception& e) {
        return TorchError(e, "evaluation");
      }
      if (!score.ok())
        return Annotate(score.status(),
                        absl::StrCat("evaluation at update ", im.step));
      eval_metrics.emplace_back("eval/score", *score);
      if (*score > im.best_score) {
        im.best_score = *score;
        im.best_step = im.step;
        if (!best.empty()) {
          RETURN_IF_ERROR(SaveCheckpoint(best));
          result.best_checkpoint = best;
        }
      }
      eval_metrics.emplace_back("eval/best_score", im.best_score);
      if (on_metrics) on_metrics(im.step, eval_metrics);
    }
    if (!latest.empty() && tc.checkpoint_every > 0 &&
        im.step % tc.checkpoint_every == 0) {
      RETURN_IF_ERROR(SaveCheckpoint(latest));
    }
  }
  if (!latest.empty()) RETURN_IF_ERROR(SaveCheckpoint(latest));
  result.steps = im.step;
  result.stopped = im.step < tc.updates;
  result.best_step = im.best_step;
  result.best_score = im.best_step >= 0 ? im.best_score : 0.0;
  // A resumed run may lack the best file (a checkpoint from a worker whose
  // best was never committed); it then reports none rather than a missing one.
  if (result.best_checkpoint.empty() && im.best_step >= 0 && !best.empty() &&
      std::filesystem::exists(best)) {
    result.best_checkpoint = best;
  }
  result.last_checkpoint = latest;
  result.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  return result;
}

int64_t Trainer::step() const { return impl_->step; }
model::SableNetImpl& Trainer::model() { return *impl_->online; }
model::SableNetImpl* Trainer::target() {
  return impl_->target.is_empty() ? nullptr : impl_->target.get();
}
std::string Trainer::device_name() const { return impl_->device.str(); }

}  // namespace mtmarl::train
