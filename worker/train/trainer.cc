#include "worker/train/trainer.h"

#include <torch/torch.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <map>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/file_util.h"
#include "common/logging.h"
#include "common/rng.h"
#include "common/status_macros.h"
#include "jobspec/legacy_keys.h"
#include "worker/algos/algorithm.h"
#include "worker/model/sable.h"

namespace mtmarl::train {

namespace {

constexpr char kFormat[] = "mtmarl-sable-checkpoint-v1";

using TensorDict = c10::Dict<std::string, at::Tensor>;

std::string ShapeString(at::IntArrayRef sizes) {
  return absl::StrCat("[", absl::StrJoin(sizes, ", "), "]");
}

at::Tensor StringTensor(const std::string& s) {
  auto t = torch::empty({static_cast<int64_t>(s.size())}, torch::kUInt8);
  std::memcpy(t.data_ptr<uint8_t>(), s.data(), s.size());
  return t;
}

std::string TensorString(const at::Tensor& t) {
  auto c = t.contiguous();
  return std::string(reinterpret_cast<const char*>(c.data_ptr<uint8_t>()),
                     c.numel());
}

// Parameters then buffers, with their full dotted names.
std::vector<std::pair<std::string, torch::Tensor>> StateTensors(
    torch::nn::Module& m) {
  std::vector<std::pair<std::string, torch::Tensor>> out;
  for (const auto& p : m.named_parameters())
    out.emplace_back(p.key(), p.value());
  for (const auto& b : m.named_buffers()) out.emplace_back(b.key(), b.value());
  return out;
}

void PutModule(TensorDict& dict, const std::string& prefix,
               torch::nn::Module& m) {
  for (auto& [name, t] : StateTensors(m)) {
    dict.insert(prefix + name, t.detach().to(torch::kCPU).clone());
  }
}

absl::Status GetModule(const TensorDict& dict, const std::string& prefix,
                       torch::nn::Module& m, const std::string& file) {
  torch::NoGradGuard no_grad;
  size_t expected = 0;
  for (auto& [name, t] : StateTensors(m)) {
    ++expected;
    const std::string key = prefix + name;
    auto it = dict.find(key);
    if (it == dict.end()) {
      return absl::InvalidArgumentError(absl::StrCat(
          file, ": checkpoint has no tensor '", key,
          "' (this model expects shape ", ShapeString(t.sizes()),
          "); it was written by another architecture — check embed_dim, "
          "num_blocks, q_head and policy_head"));
    }
    const at::Tensor& src = it->value();
    if (src.sizes() != t.sizes()) {
      return absl::InvalidArgumentError(absl::StrCat(
          file, ": tensor '", key, "' has shape ", ShapeString(src.sizes()),
          " in the checkpoint but ", ShapeString(t.sizes()),
          " in this model (another architecture or env family layout)"));
    }
    t.copy_(src);
  }
  size_t present = 0;
  for (const auto& e : dict) {
    if (e.key().rfind(prefix, 0) == 0) ++present;
  }
  if (present != expected) {
    return absl::InvalidArgumentError(absl::StrCat(
        file, ": checkpoint holds ", present, " '", prefix,
        "' tensors, this model has ", expected, " (another architecture)"));
  }
  return absl::OkStatus();
}

absl::StatusOr<TensorDict> ReadDict(const std::string& path) {
  ASSIGN_OR_RETURN(std::string bytes, ReadFile(path));
  try {
    std::vector<char> data(bytes.begin(), bytes.end());
    c10::IValue v = torch::pickle_load(data);
    if (!v.isGenericDict()) {
      return absl::InvalidArgumentError(
          absl::StrCat(path, ": not a mtmarl checkpoint"));
    }
    TensorDict dict =
        c10::impl::toTypedDict<std::string, at::Tensor>(v.toGenericDict());
    auto fmt = dict.find("format");
    if (fmt == dict.end() || TensorString(fmt->value()) != kFormat) {
      return absl::InvalidArgumentError(absl::StrCat(
          path, ": not a mtmarl checkpoint (format tag missing or not ",
          kFormat, ")"));
    }
    return dict;
  } catch (const c10::Error& e) {
    return absl::InvalidArgumentError(absl::StrCat(
        path, ": cannot read checkpoint: ", e.what_without_backtrace()));
  }
}

absl::StatusOr<CheckpointInfo> InfoFromDict(const TensorDict& dict,
                                            const std::string& path) {
  auto it = dict.find("meta");
  if (it == dict.end())
    return absl::InvalidArgumentError(absl::StrCat(path, ": no meta"));
  CheckpointInfo info;
  nlohmann::json meta;
  try {
    meta = nlohmann::json::parse(TensorString(it->value()));
  } catch (const nlohmann::json::exception& e) {
    return absl::InvalidArgumentError(
        absl::StrCat(path, ": bad meta JSON: ", e.what()));
  }
  // Files from before the unified key names still load.
  auto stored = [&](const char* key) {
    return jobspec::UpgradeLegacyKeys(
        meta.value(key, nlohmann::json::object()));
  };
  ASSIGN_OR_RETURN(info.model, model::ModelConfigFromJson(stored("model")));
  ASSIGN_OR_RETURN(info.algorithm,
                   algos::AlgoConfigFromJson(stored("algorithm")));
  ASSIGN_OR_RETURN(info.train, TrainConfigFromJson(stored("train")));
  info.meta = meta.value("meta", nlohmann::json::object());
  info.step = dict.at("step").item<int64_t>();
  if (dict.contains("best_step")) {
    info.best_step = dict.at("best_step").item<int64_t>();
    info.best_score = dict.at("best_score").item<double>();
  }
  return info;
}

absl::Status TorchError(const std::exception& e, const char* what) {
  const auto* c10e = dynamic_cast<const c10::Error*>(&e);
  return absl::InternalError(absl::StrCat(
      what,
      ": LibTorch error: ", c10e ? c10e->what_without_backtrace() : e.what()));
}

}  // namespace

absl::StatusOr<std::string> ResolveDevice(const std::string& requested) {
  const bool has_cuda = torch::cuda::is_available();
  if (requested == "auto") return std::string(has_cuda ? "cuda:0" : "cpu");
  if (requested == "cpu") return std::string("cpu");
  if (requested.rfind("cuda", 0) == 0) {
    if (!has_cuda) {
      return absl::UnavailableError(
          absl::StrCat("device '", requested,
                       "' requested but LibTorch reports no CUDA device (CPU "
                       "build or no GPU); "
                       "use --device cpu or auto"));
    }
    return requested == "cuda" ? std::string("cuda:0") : requested;
  }
  return absl::InvalidArgumentError(absl::StrCat(
      "unknown device '", requested, "'; expected auto, cpu or cuda[:K]"));
}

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
  data::Batch batch;
  std::string last_checkpoint;

  nlohmann::json MetaJson() const {
    return {{"model", model::ModelConfigToJson(options.model)},
            {"algorithm", algos::AlgoConfigToJson(options.algorithm)},
            {"train", TrainConfigToJson(options.train)},
            {"meta", options.meta}};
  }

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
    online->zero_grad();
    algos::LossResult r = algorithm->Loss(
        *online, target.is_empty() ? nullptr : target.get(), lb);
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
    TensorDict dict;
    dict.insert("format", StringTensor(kFormat));
    dict.insert("meta", StringTensor(MetaJson().dump()));
    dict.insert("step", torch::tensor(step, torch::kInt64));
    dict.insert("adam_step", torch::tensor(adam_step, torch::kInt64));
    dict.insert("best_score", torch::tensor(best_score, torch::kFloat64));
    dict.insert("best_step", torch::tensor(best_step, torch::kInt64));
    dict.insert("perm_rng", StringTensor(perm_rng.SerializeState()));
    dict.insert("source_state",
                StringTensor(source ? source->SaveState() : ""));
    PutModule(dict, "model/", *online);
    if (!target.is_empty()) PutModule(dict, "target/", *target);
    for (size_t i = 0; i < params.size(); ++i) {
      dict.insert("adam_m/" + params[i].first,
                  adam_m[i].to(torch::kCPU).clone());
      dict.insert("adam_v/" + params[i].first,
                  adam_v[i].to(torch::kCPU).clone());
    }
    std::vector<char> bytes = torch::pickle_save(c10::IValue(dict));
    RETURN_IF_ERROR(
        WriteFileAtomic(path, absl::string_view(bytes.data(), bytes.size())));
    return absl::OkStatus();
  }

  absl::Status Load(const std::string& path) {
    ASSIGN_OR_RETURN(TensorDict dict, ReadDict(path));
    ASSIGN_OR_RETURN(CheckpointInfo info, InfoFromDict(dict, path));
    if (info.algorithm.kind != options.algorithm.kind) {
      return absl::InvalidArgumentError(absl::StrCat(
          path, ": checkpoint was trained with ",
          algos::AlgorithmName(info.algorithm.kind), ", this trainer runs ",
          algos::AlgorithmName(options.algorithm.kind)));
    }
    RETURN_IF_ERROR(GetModule(dict, "model/", *online, path));
    if (!target.is_empty())
      RETURN_IF_ERROR(GetModule(dict, "target/", *target, path));
    torch::NoGradGuard no_grad;
    for (size_t i = 0; i < params.size(); ++i) {
      auto m = dict.find("adam_m/" + params[i].first);
      auto v = dict.find("adam_v/" + params[i].first);
      if (m == dict.end() || v == dict.end()) {
        return absl::InvalidArgumentError(absl::StrCat(
            path, ": no optimiser state for '", params[i].first, "'"));
      }
      adam_m[i].copy_(m->value());
      adam_v[i].copy_(v->value());
    }
    step = dict.at("step").item<int64_t>();
    adam_step = dict.at("adam_step").item<int64_t>();
    best_score = dict.at("best_score").item<double>();
    best_step = dict.at("best_step").item<int64_t>();
    RETURN_IF_ERROR(perm_rng.RestoreState(TensorString(dict.at("perm_rng"))));
    if (source != nullptr) {
      RETURN_IF_ERROR(
          source->RestoreState(TensorString(dict.at("source_state"))));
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
  ASSIGN_OR_RETURN(std::string device, ResolveDevice(options.train.device));
  std::unique_ptr<Trainer> t(new Trainer());
  Impl& im = *t->impl_;
  im.options = options;
  im.source = source;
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

absl::StatusOr<CheckpointInfo> ReadCheckpointInfo(const std::string& path) {
  try {
    ASSIGN_OR_RETURN(TensorDict dict, ReadDict(path));
    return InfoFromDict(dict, path);
  } catch (const std::exception& e) {
    return TorchError(e, "reading a checkpoint");
  }
}

absl::StatusOr<std::shared_ptr<model::SableNetImpl>> LoadModelFromCheckpoint(
    const std::string& path, const std::string& device,
    CheckpointInfo* info_out) {
  try {
    ASSIGN_OR_RETURN(TensorDict dict, ReadDict(path));
    ASSIGN_OR_RETURN(CheckpointInfo info, InfoFromDict(dict, path));
    RETURN_IF_ERROR(model::ValidateModelConfig(info.model));
    ASSIGN_OR_RETURN(std::string dev, ResolveDevice(device));
    model::SableNet net(info.model);
    RETURN_IF_ERROR(GetModule(dict, "model/", *net, path));
    net->to(torch::Device(dev));
    if (info_out != nullptr) *info_out = info;
    return net.ptr();
  } catch (const std::exception& e) {
    return TorchError(e, "loading a model checkpoint");
  }
}

}  // namespace mtmarl::train
