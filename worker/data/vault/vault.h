// File: worker/data/vault/vault.h
//
// Flashbax vaults (the OG-MARL / Oryx dataset format; docs/datasets.md,
// "Flashbax vaults"): a reader over metadata.json + the OCDBT database of
// zarr v2 leaves, the import of a vault into one of our datasets
// (`mtdata import-vault`) and the export of a dataset as a vault
// (`mtdata export-vault`).
//
// Thread-safety: VaultReader caches one decoded chunk per leaf and is NOT
// thread-safe; ImportVault / ExportVault are reentrant.
#ifndef MTMARL_WORKER_DATA_VAULT_VAULT_H_
#define MTMARL_WORKER_DATA_VAULT_VAULT_H_

#include <cstdint>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"
#include "nlohmann/json.hpp"
#include "worker/data/collect.h"
#include "worker/data/dataset.h"
#include "worker/data/vault/ocdbt.h"
#include "worker/data/vault/zarr_v2.h"

namespace mtmarl::data::vault {

// The flashbax metadata version we write (flashbax >= 0.1.2 writes 1.2).
inline constexpr double kExportVaultVersion = 1.2;
// flashbax's TIME_AXIS_MAX_LENGTH = int(10e12): the time dimension of every
// leaf's zarr shape.
inline constexpr int64_t kTimeAxisMaxLength = 10000000000000;

class VaultReader {
 public:
  struct Options {
    // tensorstore does not store chunks equal to the fill value, but a
    // missing chunk is more often a damaged copy: by default it is
    // DATA_LOSS; true reads it as fill_value.
    bool allow_missing_chunks = false;
  };
  // `dir` is the vault's uid folder (holding metadata.json). Checks the
  // metadata, every B+tree node, every leaf's `.zarray` and vault_index.
  static absl::StatusOr<std::unique_ptr<VaultReader>> Open(
      const std::string& dir, Options options);

  const nlohmann::json& metadata() const { return metadata_; }
  double version() const { return version_; }
  int64_t length() const { return length_; }  // vault_index
  // Leaf name ("observations.", "infos.legals.") -> zarr array.
  const std::map<std::string, ZarrArray>& leaves() const { return leaves_; }
  const OcdbtReader& db() const { return *db_; }

  // Reads time rows [t0, t0 + n) of batch entry `b` of `leaf` into `dst`
  // (C order, the leaf's dtype; n * prod(shape[2:]) items).
  absl::Status ReadRows(const std::string& leaf, int64_t b, int64_t t0,
                        int64_t n, void* dst);

 private:
  VaultReader() = default;
  absl::StatusOr<const std::string*> Chunk(const std::string& leaf,
                                           const ZarrArray& a,
                                           const std::vector<int64_t>& index);

  std::string dir_;
  Options options_;
  nlohmann::json metadata_;
  double version_ = 0;
  int64_t length_ = 0;
  std::unique_ptr<OcdbtReader> db_;
  std::map<std::string, ZarrArray> leaves_;
  std::map<std::string, std::pair<std::string, std::string>> cache_;
};

struct ImportVaultConfig {
  std::string vault_dir;  // the uid folder
  std::string env;        // "lbf"
  std::string task;       // "8x8-2p-2f" (or the full "lbf/8x8-2p-2f")
  std::string out_dir;    // must not exist
  Compressor compressor = Compressor::kZstd;
  int compression_level = 3;
  // Expert episodes for the reference return when the vault carries none
  // (0 = none: the normalised returns are then NaN).
  int reference_episodes = 320;
  int threads = 1;
  bool allow_missing_chunks = false;
  TaskResolver resolve_task;  // empty = the registry
};

struct ImportSummary {
  std::string out_dir;
  DatasetManifest manifest;
  double vault_version = 0;
  int64_t vault_rows = 0;    // B * vault_index
  int64_t dropped_rows = 0;  // trailing steps of unfinished episodes
  std::string manifest_sha256;
};

// Reads the vault and writes a dataset (staged in `<out>.partial`, renamed
// when complete; removed on any error, so nothing is left behind).
// INVALID_ARGUMENT for leaves or shapes that do not fit the task (both
// shapes printed), DATA_LOSS naming the key for damaged input.
absl::StatusOr<ImportSummary> ImportVault(const ImportVaultConfig& config);

struct ExportVaultConfig {
  std::string dataset_dir;
  std::string out_dir;  // the vault's uid folder, e.g. vaults/lbf/x.vlt/Good
  bool numbered_manifest = false;
  bool zstd_nodes = true;
  size_t max_leaf_entries = 4096;  // keys per B+tree leaf
  int gzip_level = 5;              // flashbax's default compressor
};

// Writes `dataset_dir` as a version-1.2 vault (layout in docs/datasets.md).
absl::Status ExportVault(const ExportVaultConfig& config);

}  // namespace mtmarl::data::vault

#endif  // MTMARL_WORKER_DATA_VAULT_VAULT_H_
