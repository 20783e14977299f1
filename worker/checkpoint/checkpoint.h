// File: worker/checkpoint/checkpoint.h
//
// The Sable checkpoint file: its one home. The trainer writes it, and reads it
// back to resume; the evaluator and mtworker read it without the trainer.
//
// One file is a torch pickle of a dict from names to tensors (strings are
// stored as uint8 tensors), written atomically (common/file_util.h). Keys, in
// the order they are written (the order is part of the format: the same state
// gives the same bytes):
//   format                 kFormatTag
//   meta                   JSON {"model", "algorithm", "train": the configs,
//                          "meta": the caller's meta (kMeta* keys below)}
//   step, adam_step        int64 scalars: updates done, Adam's step count
//   best_score, best_step  float64 / int64 scalars: the best evaluation so far
//                          (best_step -1 and best_score -inf: none yet)
//   perm_rng, source_state strings: permutation RNG and batch-source state
//   model/<name>           online parameters, then buffers
//   target/<name>          the target network's, when the algorithm has one
//   adam_m/<name>, adam_v/<name>  Adam moments of each online parameter
// Reading checks the format tag; loading weights checks every tensor's name
// and shape against the module and names the first mismatch.
//
// CheckpointWriter and CheckpointReader each own one file's dict; neither is
// thread-safe. The free functions are stateless.
#ifndef MTMARL_WORKER_CHECKPOINT_CHECKPOINT_H_
#define MTMARL_WORKER_CHECKPOINT_CHECKPOINT_H_

#include <cstdint>
#include <memory>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "jobspec/algo_config.h"
#include "jobspec/model_config.h"
#include "jobspec/train_config.h"
#include "nlohmann/json.hpp"

namespace at {
class Tensor;
}
namespace torch::nn {
class Module;
}
namespace mtmarl::model {
class SableNetImpl;
}

namespace mtmarl::checkpoint {

inline constexpr char kFormatTag[] = "mtmarl-sable-checkpoint-v1";

// File names inside a training run's out_dir.
inline constexpr char kLatestCheckpoint[] = "checkpoint.pt";
inline constexpr char kBestCheckpoint[] = "best.pt";

// The caller-meta keys RunTraining writes and the evaluator reads.
inline constexpr char kMetaFamily[] = "family";
inline constexpr char kMetaLayoutTasks[] = "layout_tasks";
inline constexpr char kMetaWithAgentId[] = "with_agent_id";
inline constexpr char kMetaTrainTasks[] = "train_tasks";
inline constexpr char kMetaReferenceReturns[] = "reference_returns";
inline constexpr char kMetaDatasetDirs[] = "dataset_dirs";
// {"mean": [...], "std": [...]} when trained with standardise_obs.
inline constexpr char kMetaObsStandardisation[] = "obs_standardisation";
// Which code trained it, and on which device (docs/architecture.md,
// "Provenance"): common/provenance.h's JSON plus "device".
inline constexpr char kMetaProvenance[] = "provenance";

// A checkpoint's configs, meta and progress.
struct CheckpointInfo {
  model::ModelConfig model;
  algos::AlgoConfig algorithm;
  train::TrainConfig train;
  nlohmann::json meta;
  int64_t step = 0;
  // The best evaluation up to `step` (-1: none yet) and its score.
  int64_t best_step = -1;
  double best_score = 0.0;
};

// What a resume needs besides the weights and the Adam moments.
struct ResumeState {
  int64_t adam_step = 0;
  std::string perm_rng;      // mtmarl::Rng::SerializeState()
  std::string source_state;  // BatchSource::SaveState()
};

// Builds one checkpoint file in memory, then writes it. Call AddModule for
// "model/" then "target/" (if any), then AddAdamMoments per online parameter
// in the module's order: the calls fix the key order.
class CheckpointWriter {
 public:
  CheckpointWriter(const CheckpointInfo& info, const ResumeState& resume);
  ~CheckpointWriter();
  CheckpointWriter(const CheckpointWriter&) = delete;
  CheckpointWriter& operator=(const CheckpointWriter&) = delete;

  // Copies `module`'s parameters then buffers to the CPU, under `prefix`.
  void AddModule(const std::string& prefix, torch::nn::Module& module);
  void AddAdamMoments(const std::string& name, const at::Tensor& m,
                      const at::Tensor& v);
  // Pickles the dict and writes it with WriteFileAtomic (fsync'ed).
  absl::Status Write(const std::string& path) const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// One checkpoint file read into memory.
class CheckpointReader {
 public:
  // Reads `path` and its format tag and meta. NOT_FOUND if it does not exist;
  // INVALID_ARGUMENT if it is not a checkpoint or its meta is malformed.
  static absl::StatusOr<std::unique_ptr<CheckpointReader>> Open(
      const std::string& path);
  ~CheckpointReader();
  CheckpointReader(const CheckpointReader&) = delete;
  CheckpointReader& operator=(const CheckpointReader&) = delete;

  const CheckpointInfo& info() const;
  // Copies the tensors under `prefix` into `module`'s parameters and buffers.
  // INVALID_ARGUMENT (naming the tensor and shapes) when one is missing, has
  // another shape, or the file holds tensors the module does not have.
  absl::Status LoadModule(const std::string& prefix,
                          torch::nn::Module& module) const;
  // Copies the Adam moments of parameter `name` into `m` and `v`.
  absl::Status LoadAdamMoments(const std::string& name, at::Tensor& m,
                               at::Tensor& v) const;
  // INVALID_ARGUMENT naming the first missing key.
  absl::StatusOr<ResumeState> resume_state() const;

 private:
  CheckpointReader();
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// A checkpoint's configs and meta, read without building a network.
absl::StatusOr<CheckpointInfo> ReadCheckpointInfo(const std::string& path);

// Builds the network described by a checkpoint and loads its online weights
// (for evaluation). `device` as for model::ResolveDevice.
absl::StatusOr<std::shared_ptr<model::SableNetImpl>> LoadModelFromCheckpoint(
    const std::string& path, const std::string& device, CheckpointInfo* info);

}  // namespace mtmarl::checkpoint

#endif  // MTMARL_WORKER_CHECKPOINT_CHECKPOINT_H_
