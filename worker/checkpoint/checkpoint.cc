#include "worker/checkpoint/checkpoint.h"

#include <torch/torch.h>

#include <cstring>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/file_util.h"
#include "common/status_macros.h"
#include "jobspec/legacy_keys.h"
#include "worker/model/device.h"
#include "worker/model/sable.h"

namespace mtmarl::checkpoint {

namespace {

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

absl::Status TorchError(const std::exception& e, absl::string_view what) {
  const auto* c10e = dynamic_cast<const c10::Error*>(&e);
  return absl::InternalError(absl::StrCat(
      what,
      ": LibTorch error: ", c10e ? c10e->what_without_backtrace() : e.what()));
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
    if (fmt == dict.end() || TensorString(fmt->value()) != kFormatTag) {
      return absl::InvalidArgumentError(absl::StrCat(
          path, ": not a mtmarl checkpoint (format tag missing or not ",
          kFormatTag, ")"));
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
  ASSIGN_OR_RETURN(info.train, train::TrainConfigFromJson(stored("train")));
  info.meta = meta.value("meta", nlohmann::json::object());
  info.step = dict.at("step").item<int64_t>();
  if (dict.contains("best_step")) {
    info.best_step = dict.at("best_step").item<int64_t>();
    info.best_score = dict.at("best_score").item<double>();
  }
  return info;
}

}  // namespace

// --------------------------------------------------------------- writer ---

struct CheckpointWriter::Impl {
  TensorDict dict;
};

CheckpointWriter::CheckpointWriter(const CheckpointInfo& info,
                                   const ResumeState& resume)
    : impl_(std::make_unique<Impl>()) {
  const nlohmann::json meta = {
      {"model", model::ModelConfigToJson(info.model)},
      {"algorithm", algos::AlgoConfigToJson(info.algorithm)},
      {"train", train::TrainConfigToJson(info.train)},
      {"meta", info.meta}};
  TensorDict& dict = impl_->dict;
  dict.insert("format", StringTensor(kFormatTag));
  dict.insert("meta", StringTensor(meta.dump()));
  dict.insert("step", torch::tensor(info.step, torch::kInt64));
  dict.insert("adam_step", torch::tensor(resume.adam_step, torch::kInt64));
  dict.insert("best_score", torch::tensor(info.best_score, torch::kFloat64));
  dict.insert("best_step", torch::tensor(info.best_step, torch::kInt64));
  dict.insert("perm_rng", StringTensor(resume.perm_rng));
  dict.insert("source_state", StringTensor(resume.source_state));
}

CheckpointWriter::~CheckpointWriter() = default;

void CheckpointWriter::AddModule(const std::string& prefix,
                                 torch::nn::Module& module) {
  for (auto& [name, t] : StateTensors(module)) {
    impl_->dict.insert(prefix + name, t.detach().to(torch::kCPU).clone());
  }
}

void CheckpointWriter::AddAdamMoments(const std::string& name,
                                      const at::Tensor& m,
                                      const at::Tensor& v) {
  impl_->dict.insert("adam_m/" + name, m.to(torch::kCPU).clone());
  impl_->dict.insert("adam_v/" + name, v.to(torch::kCPU).clone());
}

absl::Status CheckpointWriter::Write(const std::string& path) const {
  std::vector<char> bytes;
  try {
    bytes = torch::pickle_save(c10::IValue(impl_->dict));
  } catch (const std::exception& e) {
    return TorchError(e, absl::StrCat("writing checkpoint '", path, "'"));
  }
  return WriteFileAtomic(path, absl::string_view(bytes.data(), bytes.size()));
}

// --------------------------------------------------------------- reader ---

struct CheckpointReader::Impl {
  std::string path;
  TensorDict dict;
  CheckpointInfo info;
};

CheckpointReader::CheckpointReader() : impl_(std::make_unique<Impl>()) {}
CheckpointReader::~CheckpointReader() = default;

absl::StatusOr<std::unique_ptr<CheckpointReader>> CheckpointReader::Open(
    const std::string& path) {
  try {
    std::unique_ptr<CheckpointReader> r(new CheckpointReader());
    r->impl_->path = path;
    ASSIGN_OR_RETURN(r->impl_->dict, ReadDict(path));
    ASSIGN_OR_RETURN(r->impl_->info, InfoFromDict(r->impl_->dict, path));
    return r;
  } catch (const std::exception& e) {
    return TorchError(e, absl::StrCat("reading checkpoint '", path, "'"));
  }
}

const CheckpointInfo& CheckpointReader::info() const { return impl_->info; }

absl::Status CheckpointReader::LoadModule(const std::string& prefix,
                                          torch::nn::Module& module) const {
  const TensorDict& dict = impl_->dict;
  const std::string& file = impl_->path;
  try {
    torch::NoGradGuard no_grad;
    size_t expected = 0;
    for (auto& [name, t] : StateTensors(module)) {
      ++expected;
      const std::string key = prefix + name;
      auto it = dict.find(key);
      if (it == dict.end()) {
        return absl::InvalidArgumentError(absl::StrCat(
            file, ": checkpoint has no tensor '", key,
            "' (this model expects shape ", ShapeString(t.sizes()),
            "); it was written by another architecture — check embed_dim, "
            "blocks, q_head and policy_head"));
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
  } catch (const std::exception& e) {
    return TorchError(e,
                      absl::StrCat("loading '", prefix, "' from '", file, "'"));
  }
}

absl::Status CheckpointReader::LoadAdamMoments(const std::string& name,
                                               at::Tensor& m,
                                               at::Tensor& v) const {
  const TensorDict& dict = impl_->dict;
  auto mi = dict.find("adam_m/" + name);
  auto vi = dict.find("adam_v/" + name);
  if (mi == dict.end() || vi == dict.end()) {
    return absl::InvalidArgumentError(
        absl::StrCat(impl_->path, ": no optimiser state for '", name, "'"));
  }
  try {
    torch::NoGradGuard no_grad;
    m.copy_(mi->value());
    v.copy_(vi->value());
    return absl::OkStatus();
  } catch (const std::exception& e) {
    return TorchError(e, absl::StrCat("loading the optimiser state of '", name,
                                      "' from '", impl_->path, "'"));
  }
}

absl::StatusOr<ResumeState> CheckpointReader::resume_state() const {
  const TensorDict& dict = impl_->dict;
  for (const char* key :
       {"adam_step", "best_score", "best_step", "perm_rng", "source_state"}) {
    if (!dict.contains(key)) {
      return absl::InvalidArgumentError(absl::StrCat(
          impl_->path, ": checkpoint has no '", key, "' (cannot resume)"));
    }
  }
  try {
    ResumeState s;
    s.adam_step = dict.at("adam_step").item<int64_t>();
    s.perm_rng = TensorString(dict.at("perm_rng"));
    s.source_state = TensorString(dict.at("source_state"));
    return s;
  } catch (const std::exception& e) {
    return TorchError(
        e, absl::StrCat("reading the resume state of '", impl_->path, "'"));
  }
}

// -------------------------------------------------------- free functions ---

absl::StatusOr<CheckpointInfo> ReadCheckpointInfo(const std::string& path) {
  ASSIGN_OR_RETURN(std::unique_ptr<CheckpointReader> reader,
                   CheckpointReader::Open(path));
  return reader->info();
}

absl::StatusOr<std::shared_ptr<model::SableNetImpl>> LoadModelFromCheckpoint(
    const std::string& path, const std::string& device,
    CheckpointInfo* info_out) {
  ASSIGN_OR_RETURN(std::unique_ptr<CheckpointReader> reader,
                   CheckpointReader::Open(path));
  const CheckpointInfo& info = reader->info();
  RETURN_IF_ERROR(model::ValidateModelConfig(info.model));
  ASSIGN_OR_RETURN(std::string dev, model::ResolveDevice(device));
  try {
    model::SableNet net(info.model);
    RETURN_IF_ERROR(reader->LoadModule("model/", *net));
    net->to(torch::Device(dev));
    if (info_out != nullptr) *info_out = info;
    return net.ptr();
  } catch (const std::exception& e) {
    return TorchError(e, "loading a model checkpoint");
  }
}

}  // namespace mtmarl::checkpoint
