// File: worker/data/dataset.h
//
// One task's offline dataset on disk (docs/datasets.md): a Zarr v2 group
// directory with one array per field, chunked along time, plus
// `manifest.json` (task, config, seed, sizes, reference return, per-rollout
// returns, and the SHA-256 of every chunk). Rows are time steps of complete
// episodes, concatenated in (rollout, episode) order.
//
//   observations  [T, N, O]  <f4   native per-agent observation (no agent id)
//   actions       [T, N]     <i4   action taken at step t
//   legal         [T, N, A]  |b1   legal-action mask before step t
//   rewards       [T, N]     <f4   per-agent rewards of step t
//   team_rewards  [T]        <f4   team reward of step t (the return's reward)
//   terminated    [T]        |b1   env end condition at step t (docs/envs.md,
//   'Episode ends') truncated     [T]        |b1   time limit at step t (and
//   not terminated) rollout       [T]        <i4   rollout (checkpoint) index
//   of the step
//
// DatasetWriter streams rows into a directory; DatasetReader opens a finished
// dataset, checks the manifest against the arrays and verifies every chunk it
// loads. Writers are single-threaded; a DatasetReader is thread-safe.
#ifndef MTMARL_WORKER_DATA_DATASET_H_
#define MTMARL_WORKER_DATA_DATASET_H_

#include <array>
#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "nlohmann/json.hpp"
#include "worker/data/zarr.h"

namespace mtmarl::data {

enum Field : int {
  kObservations = 0,
  kActions,
  kLegal,
  kRewards,
  kTeamRewards,
  kTerminated,
  kTruncated,
  kRollout,
  kNumFields
};
const char* FieldName(Field field);
DType FieldDType(Field field);

inline constexpr char kManifestFile[] = "manifest.json";
inline constexpr char kDatasetFormat[] = "mtmarl-dataset";
inline constexpr int kDatasetFormatVersion = 1;

// Returns of the episodes of one rollout (one "checkpoint" of the emulated
// learner), and where its rows are.
struct CheckpointStats {
  int rollout = 0;
  double quality = 0.0;  // behaviour-policy quality q used for this rollout
  int64_t episodes = 0;
  int64_t timesteps = 0;
  int64_t first_row = 0;  // rows [first_row, first_row + timesteps)
  double return_mean = 0.0;
  double return_std = 0.0;  // population std
  double return_min = 0.0;
  double return_max = 0.0;
};

// The expert's return: the normaliser of reported returns (docs/datasets.md).
struct ReferenceReturn {
  double mean = 0.0;
  double std = 0.0;
  int episodes = 0;
  uint64_t seed = 0;
  std::string policy = "expert";
};

struct DatasetManifest {
  int format_version = kDatasetFormatVersion;
  std::string task;            // "lbf/8x8-2p-2f"
  std::string family;          // "lbf"
  nlohmann::json task_config;  // the task's full env config
  int num_agents = 0;
  int obs_dim = 0;
  int num_actions = 0;
  int time_limit = 0;
  uint64_t seed = 0;
  int rollouts = 0;
  int episodes_per_rollout = 0;
  int64_t episodes = 0;
  int64_t timesteps = 0;
  nlohmann::json quality_schedule;  // {"kind": "power", "exponent": p, ...}
  ReferenceReturn reference;
  std::vector<CheckpointStats> checkpoints;  // one per rollout, in order
  std::string compressor = "zstd";
  int compression_level = 3;
  std::map<std::string, ArrayMeta> arrays;  // field name -> layout
  std::map<std::string, std::string>
      chunk_sha256;  // "observations/3.0.0" -> hex
  // Zarr metadata files ("observations/.zarray", ".zattrs", ".zgroup", ...)
  // -> sha256 hex, checked by DatasetReader::VerifyAll. Empty in datasets
  // written before it existed (then only the chunks are verified).
  std::map<std::string, std::string> metadata_sha256;
  nlohmann::json collection;  // free-form provenance (tool, flags)

  nlohmann::json ToJson() const;
  // `where` names the file in errors.
  static absl::StatusOr<DatasetManifest> FromJson(const nlohmann::json& j,
                                                  const std::string& where);
};

// The checkpoint list's one JSON form: the manifest's "checkpoints" and the
// collection resume state's (docs/datasets.md, '3. Storage format', the
// checkpoint list).
nlohmann::json CheckpointsToJson(const std::vector<CheckpointStats>& list);
// Parses and checks a checkpoint list: exactly `rollouts` entries, entry r is
// rollout r, its rows start where the previous entry's end (the first at 0),
// and together they cover `rows` rows. INVALID_ARGUMENT prefixed by `where`
// otherwise (also for a missing or mistyped field).
absl::StatusOr<std::vector<CheckpointStats>> CheckpointsFromJson(
    const nlohmann::json& list, int rollouts, int64_t rows,
    const std::string& where);

// Reads `<dir>/manifest.json`. NOT_FOUND if `dir` does not exist;
// INVALID_ARGUMENT if it is not an mtmarl dataset (no/foreign manifest).
absl::StatusOr<DatasetManifest> ReadManifest(const std::string& dir);

// Quality subsets of the paper's ablation (App. "Dataset quality"): low = the
// first two thirds of the rollouts (3j < 2R), high = the last third.
enum class QualityFilter { kAll, kLow, kHigh };
absl::StatusOr<QualityFilter> ParseQualityFilter(
    const std::string& name);  // all|low|high
const char* QualityFilterName(QualityFilter filter);
bool RolloutInSubset(int rollout, int num_rollouts, QualityFilter filter);

// Streams steps into a dataset directory. Not thread-safe.
class DatasetWriter {
 public:
  struct Layout {
    int num_agents = 0;
    int obs_dim = 0;
    int num_actions = 0;
    Compressor compressor = Compressor::kZstd;
    int level = 3;
    int64_t chunk_target_bytes = 1 << 19;  // ~512 KiB of raw data per chunk
  };
  // `dir` must exist (it is the staging directory of a collection).
  static absl::StatusOr<std::unique_ptr<DatasetWriter>> Create(
      const std::string& dir, const Layout& layout);

  // Appends `n` steps; each pointer holds n rows of its field (bools as 0/1).
  absl::Status Append(int64_t n, const float* obs, const int32_t* actions,
                      const uint8_t* legal, const float* rewards,
                      const float* team_rewards, const uint8_t* terminated,
                      const uint8_t* truncated, const int32_t* rollout);

  // Writes partial chunks so that every appended row is on disk, and returns
  // the state needed by Restore (rows and chunk hashes).
  absl::StatusOr<nlohmann::json> Commit();
  // Resumes after Commit's state was persisted (see ArrayWriter::Restore).
  absl::Status Restore(const nlohmann::json& state);

  // Writes `.zarray`/`.zattrs` of every field, `.zgroup`, root `.zattrs` and
  // `manifest.json` (after filling its arrays, chunk hashes, compressor and
  // timesteps).
  absl::Status Finish(DatasetManifest* manifest);

  int64_t rows() const { return writers_[0]->rows(); }

 private:
  DatasetWriter() = default;
  std::string dir_;
  Layout layout_;
  std::array<std::unique_ptr<ArrayWriter>, kNumFields> writers_;
};

// An opened, validated dataset. Thread-safe.
class DatasetReader {
 public:
  // Opens a dataset written by DatasetWriter: reads the manifest, opens every
  // array and checks shapes/dtypes against it. Chunks are verified as read.
  static absl::StatusOr<std::unique_ptr<DatasetReader>> Open(
      const std::string& dir);

  const std::string& dir() const { return dir_; }
  const DatasetManifest& manifest() const { return manifest_; }
  const ArrayReader& array(Field field) const { return *arrays_[field]; }
  int64_t rows() const { return manifest_.timesteps; }

  // Reads every chunk of every array and checks its hash, and the hashes of
  // the Zarr metadata files the manifest lists (mtdata verify).
  absl::Status VerifyAll() const;

 private:
  DatasetReader() = default;
  std::string dir_;
  DatasetManifest manifest_;
  std::array<std::unique_ptr<ArrayReader>, kNumFields> arrays_;
};

}  // namespace mtmarl::data

#endif  // MTMARL_WORKER_DATA_DATASET_H_
