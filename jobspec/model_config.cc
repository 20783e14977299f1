#include "jobspec/model_config.h"

#include <vector>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "jobspec/key_error.h"

namespace mtmarl::model {

using jobspec::CheckKnownKeys;
using jobspec::KeyError;

const char* QHeadKindName(QHeadKind kind) {
  switch (kind) {
    case QHeadKind::kNone:
      return "none";
    case QHeadKind::kScalar:
      return "scalar";
    case QHeadKind::kHlGauss:
      return "hl_gauss";
  }
  return "?";
}

absl::StatusOr<QHeadKind> ParseQHeadKind(const std::string& name) {
  if (name == "none") return QHeadKind::kNone;
  if (name == "scalar" || name == "mse") return QHeadKind::kScalar;
  if (name == "hl_gauss" || name == "hlgauss") return QHeadKind::kHlGauss;
  return absl::InvalidArgumentError(absl::StrCat(
      "unknown q_head '", name, "'; expected one of none, scalar, hl_gauss"));
}

absl::Status ValidateModelSettings(const ModelConfig& c) {
  if (c.embed_dim <= 0) return KeyError("model.embed_dim", "must be > 0");
  if (c.heads <= 0) return KeyError("model.heads", "must be > 0");
  if (c.blocks <= 0) return KeyError("model.blocks", "must be > 0");
  if (c.embed_dim % (c.heads * c.heads) != 0) {
    return KeyError("model.embed_dim",
                    absl::StrCat(c.embed_dim, " must be divisible by heads^2 (",
                                 c.heads, "^2 = ", c.heads * c.heads,
                                 "): GroupNorm splits each head of size D/H "
                                 "into H groups (docs/models.md, 'Network')"));
  }
  if (!(c.decay_scaling > 0.0 && c.decay_scaling <= 1.0)) {
    return KeyError("model.decay_scaling", "must be in (0, 1]");
  }
  if (c.q_head == QHeadKind::kHlGauss) {
    if (c.hl_gauss_bins < 2) {
      return KeyError("model.hl_gauss_bins", "must be >= 2");
    }
    if (!(c.value_max > c.value_min)) {
      return KeyError("model.value_max",
                      "must be > value_min (HL-Gauss support)");
    }
    if (!(c.hl_gauss_sigma_ratio > 0)) {
      return KeyError("model.hl_gauss_sigma_ratio", "must be > 0");
    }
  }
  if (!c.policy_head && c.q_head == QHeadKind::kNone) {
    return KeyError("model.q_head", "the network needs at least one head");
  }
  if (c.chunk_steps < 0) {
    return KeyError("model.chunk_steps", "must be >= 0 (0 = auto)");
  }
  return absl::OkStatus();
}

absl::Status ValidateModelConfig(const ModelConfig& c) {
  if (c.obs_width <= 0) return KeyError("model.obs_width", "must be > 0");
  if (c.num_actions <= 0) return KeyError("model.num_actions", "must be > 0");
  return ValidateModelSettings(c);
}

nlohmann::json ModelConfigToJson(const ModelConfig& c) {
  return nlohmann::json{{"obs_width", c.obs_width},
                        {"num_actions", c.num_actions},
                        {"embed_dim", c.embed_dim},
                        {"heads", c.heads},
                        {"blocks", c.blocks},
                        {"decay_scaling", c.decay_scaling},
                        {"policy_head", c.policy_head},
                        {"q_head", QHeadKindName(c.q_head)},
                        {"hl_gauss_bins", c.hl_gauss_bins},
                        {"value_min", c.value_min},
                        {"value_max", c.value_max},
                        {"hl_gauss_sigma_ratio", c.hl_gauss_sigma_ratio},
                        {"ffn_zero_init", c.ffn_zero_init},
                        {"chunk_steps", c.chunk_steps},
                        {"zero_token_after_pad", c.zero_token_after_pad}};
}

absl::StatusOr<ModelConfig> ModelConfigFromJson(const nlohmann::json& j) {
  if (!j.is_object()) {
    return absl::InvalidArgumentError("model config must be a JSON object");
  }
  static const std::vector<std::string> kKeys = {
      "obs_width",     "num_actions", "embed_dim",
      "heads",         "blocks",      "decay_scaling",
      "policy_head",   "q_head",      "hl_gauss_bins",
      "value_min",     "value_max",   "hl_gauss_sigma_ratio",
      "ffn_zero_init", "chunk_steps", "zero_token_after_pad"};
  RETURN_IF_ERROR(CheckKnownKeys(j, "model", kKeys));
  ModelConfig c;
  try {
    c.obs_width = j.value("obs_width", c.obs_width);
    c.num_actions = j.value("num_actions", c.num_actions);
    c.embed_dim = j.value("embed_dim", c.embed_dim);
    c.heads = j.value("heads", c.heads);
    c.blocks = j.value("blocks", c.blocks);
    c.decay_scaling = j.value("decay_scaling", c.decay_scaling);
    c.policy_head = j.value("policy_head", c.policy_head);
    if (j.contains("q_head")) {
      auto kind = ParseQHeadKind(j.at("q_head").get<std::string>());
      if (!kind.ok()) return kind.status();
      c.q_head = *kind;
    }
    c.hl_gauss_bins = j.value("hl_gauss_bins", c.hl_gauss_bins);
    c.value_min = j.value("value_min", c.value_min);
    c.value_max = j.value("value_max", c.value_max);
    c.hl_gauss_sigma_ratio =
        j.value("hl_gauss_sigma_ratio", c.hl_gauss_sigma_ratio);
    c.ffn_zero_init = j.value("ffn_zero_init", c.ffn_zero_init);
    c.chunk_steps = j.value("chunk_steps", c.chunk_steps);
    c.zero_token_after_pad =
        j.value("zero_token_after_pad", c.zero_token_after_pad);
  } catch (const nlohmann::json::exception& e) {
    return absl::InvalidArgumentError(
        absl::StrCat("model config: wrong value type: ", e.what()));
  }
  return c;
}

int QHeadOutputs(const ModelConfig& c) {
  switch (c.q_head) {
    case QHeadKind::kNone:
      return 0;
    case QHeadKind::kScalar:
      return c.num_actions;
    case QHeadKind::kHlGauss:
      return c.num_actions * c.hl_gauss_bins;
  }
  return 0;
}

int64_t ExpectedParameterCount(const ModelConfig& c) {
  const int64_t d = c.embed_dim, o = c.obs_width, a = c.num_actions;
  const int64_t l = c.blocks, h = c.heads;
  const int64_t aq = c.q_head == QHeadKind::kNone ? 0 : QHeadOutputs(c);
  // The closed form of docs/models.md, 'Network' (both heads present).
  int64_t total = (21 * l + 2) * d * d + d * (o + 2 * a + aq + 7) + 5 * l * d +
                  6 * l * d / h + o + a + aq;
  // The closed form already includes A_q; a missing Q head also drops its
  // first dense layer and RMSNorm (D^2 + 2D), a missing policy head all of it.
  if (c.q_head == QHeadKind::kNone) total -= d * d + 2 * d;
  if (!c.policy_head) total -= d * d + 2 * d + d * a + a;
  return total;
}

}  // namespace mtmarl::model
