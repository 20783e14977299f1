#include "worker/data/dataset.h"

#include <sys/stat.h>

#include <filesystem>
#include <utility>

#include "absl/strings/str_cat.h"
#include "common/file_util.h"
#include "common/status_macros.h"

namespace mtmarl::data {
namespace {

struct FieldInfo {
  const char* name;
  DType dtype;
  const char* dims;  // xarray-style dimension names, comma separated
};

constexpr FieldInfo kFields[kNumFields] = {
    {"observations", DType::kFloat32, "time,agent,feature"},
    {"actions", DType::kInt32, "time,agent"},
    {"legal", DType::kBool, "time,agent,action"},
    {"rewards", DType::kFloat32, "time,agent"},
    {"team_rewards", DType::kFloat32, "time"},
    {"terminated", DType::kBool, "time"},
    {"truncated", DType::kBool, "time"},
    {"rollout", DType::kInt32, "time"},
};

std::vector<int64_t> InnerShape(Field f, int n, int o, int a) {
  switch (f) {
    case kObservations:
      return {n, o};
    case kLegal:
      return {n, a};
    case kActions:
    case kRewards:
      return {n};
    default:
      return {};
  }
}

nlohmann::json Dims(Field f) {
  nlohmann::json dims = nlohmann::json::array();
  std::string s = kFields[f].dims;
  size_t pos = 0;
  while (pos <= s.size()) {
    size_t next = s.find(',', pos);
    if (next == std::string::npos) next = s.size();
    dims.push_back(s.substr(pos, next - pos));
    pos = next + 1;
  }
  return dims;
}

bool IsDir(const std::string& path) {
  struct stat st;
  return ::stat(path.c_str(), &st) == 0 && S_ISDIR(st.st_mode);
}

}  // namespace

const char* FieldName(Field field) { return kFields[field].name; }
DType FieldDType(Field field) { return kFields[field].dtype; }

// ------------------------------------------------------------- manifest ---

nlohmann::json DatasetManifest::ToJson() const {
  nlohmann::json j;
  j["format"] = kDatasetFormat;
  j["format_version"] = format_version;
  j["task"] = task;
  j["family"] = family;
  j["task_config"] = task_config;
  j["spec"] = {{"num_agents", num_agents},
               {"obs_dim", obs_dim},
               {"num_actions", num_actions},
               {"time_limit", time_limit}};
  j["seed"] = seed;
  j["rollouts"] = rollouts;
  j["episodes_per_rollout"] = episodes_per_rollout;
  j["episodes"] = episodes;
  j["timesteps"] = timesteps;
  j["quality_schedule"] = quality_schedule;
  j["reference_return"] = {{"mean", reference.mean},
                           {"std", reference.std},
                           {"episodes", reference.episodes},
                           {"seed", reference.seed},
                           {"policy", reference.policy}};
  j["checkpoints"] = CheckpointsToJson(checkpoints);
  j["compressor"] = compressor;
  j["compression_level"] = compression_level;
  nlohmann::json arr = nlohmann::json::object();
  for (const auto& [name, meta] : arrays) arr[name] = meta.ToZarrJson();
  j["arrays"] = std::move(arr);
  j["chunk_sha256"] = chunk_sha256;
  if (!metadata_sha256.empty()) j["metadata_sha256"] = metadata_sha256;
  j["collection"] =
      collection.is_null() ? nlohmann::json::object() : collection;
  return j;
}

absl::StatusOr<DatasetManifest> DatasetManifest::FromJson(
    const nlohmann::json& j, const std::string& where) {
  try {
    if (!j.is_object() || j.value("format", "") != kDatasetFormat) {
      return absl::InvalidArgumentError(absl::StrCat(
          where, ": not an mtmarl dataset manifest (missing \"format\": \"",
          kDatasetFormat,
          "\"); was this directory written by `mtdata collect`?"));
    }
    DatasetManifest m;
    m.format_version = j.at("format_version").get<int>();
    if (m.format_version != kDatasetFormatVersion) {
      return absl::InvalidArgumentError(absl::StrCat(
          where, ": format_version ", m.format_version,
          " unsupported (this build reads ", kDatasetFormatVersion, ")"));
    }
    m.task = j.at("task").get<std::string>();
    m.family = j.at("family").get<std::string>();
    m.task_config = j.value("task_config", nlohmann::json::object());
    const auto& spec = j.at("spec");
    m.num_agents = spec.at("num_agents").get<int>();
    m.obs_dim = spec.at("obs_dim").get<int>();
    m.num_actions = spec.at("num_actions").get<int>();
    m.time_limit = spec.at("time_limit").get<int>();
    m.seed = j.at("seed").get<uint64_t>();
    m.rollouts = j.at("rollouts").get<int>();
    m.episodes_per_rollout = j.at("episodes_per_rollout").get<int>();
    m.episodes = j.at("episodes").get<int64_t>();
    m.timesteps = j.at("timesteps").get<int64_t>();
    m.quality_schedule = j.value("quality_schedule", nlohmann::json::object());
    const auto& ref = j.at("reference_return");
    m.reference.mean = ref.at("mean").get<double>();
    m.reference.std = ref.at("std").get<double>();
    m.reference.episodes = ref.at("episodes").get<int>();
    m.reference.seed = ref.value("seed", uint64_t{0});
    m.reference.policy = ref.value("policy", std::string("expert"));
    m.compressor = j.at("compressor").get<std::string>();
    m.compression_level = j.value("compression_level", 3);
    for (const auto& [name, z] : j.at("arrays").items()) {
      ASSIGN_OR_RETURN(
          ArrayMeta meta,
          ArrayMeta::FromZarrJson(z, absl::StrCat(where, " arrays.", name)));
      m.arrays[name] = std::move(meta);
    }
    m.chunk_sha256 =
        j.at("chunk_sha256").get<std::map<std::string, std::string>>();
    if (j.contains("metadata_sha256")) {
      m.metadata_sha256 =
          j.at("metadata_sha256").get<std::map<std::string, std::string>>();
    }
    m.collection = j.value("collection", nlohmann::json::object());
    if (m.num_agents <= 0 || m.obs_dim <= 0 || m.num_actions <= 0 ||
        m.rollouts <= 0) {
      return absl::InvalidArgumentError(
          absl::StrCat(where, ": non-positive sizes in manifest"));
    }
    ASSIGN_OR_RETURN(m.checkpoints,
                     CheckpointsFromJson(j.at("checkpoints"), m.rollouts,
                                         m.timesteps, where));
    return m;
  } catch (const nlohmann::json::exception& e) {
    return absl::InvalidArgumentError(
        absl::StrCat(where, ": malformed manifest: ", e.what()));
  }
}

nlohmann::json CheckpointsToJson(const std::vector<CheckpointStats>& list) {
  nlohmann::json out = nlohmann::json::array();
  for (const CheckpointStats& c : list) {
    out.push_back({{"rollout", c.rollout},
                   {"quality", c.quality},
                   {"episodes", c.episodes},
                   {"timesteps", c.timesteps},
                   {"first_row", c.first_row},
                   {"return_mean", c.return_mean},
                   {"return_std", c.return_std},
                   {"return_min", c.return_min},
                   {"return_max", c.return_max}});
  }
  return out;
}

absl::StatusOr<std::vector<CheckpointStats>> CheckpointsFromJson(
    const nlohmann::json& list, int rollouts, int64_t rows,
    const std::string& where) {
  std::vector<CheckpointStats> out;
  try {
    if (!list.is_array()) {
      return absl::InvalidArgumentError(
          absl::StrCat(where, ": \"checkpoints\" is not a list"));
    }
    for (const auto& c : list) {
      CheckpointStats s;
      s.rollout = c.at("rollout").get<int>();
      s.quality = c.at("quality").get<double>();
      s.episodes = c.at("episodes").get<int64_t>();
      s.timesteps = c.at("timesteps").get<int64_t>();
      s.first_row = c.at("first_row").get<int64_t>();
      s.return_mean = c.at("return_mean").get<double>();
      s.return_std = c.at("return_std").get<double>();
      s.return_min = c.at("return_min").get<double>();
      s.return_max = c.at("return_max").get<double>();
      out.push_back(s);
    }
  } catch (const nlohmann::json::exception& e) {
    return absl::InvalidArgumentError(
        absl::StrCat(where, ": malformed checkpoint list: ", e.what()));
  }
  if (static_cast<int>(out.size()) != rollouts) {
    return absl::InvalidArgumentError(absl::StrCat(where, ": ", out.size(),
                                                   " checkpoints listed for ",
                                                   rollouts, " rollouts"));
  }
  int64_t row = 0;
  for (int r = 0; r < rollouts; ++r) {
    const CheckpointStats& c = out[r];
    if (c.rollout != r || c.first_row != row || c.timesteps < 0) {
      return absl::InvalidArgumentError(absl::StrCat(
          where, ": checkpoint ", r, " has inconsistent rollout/first_row"));
    }
    row += c.timesteps;
  }
  if (row != rows) {
    return absl::InvalidArgumentError(absl::StrCat(
        where, ": checkpoints cover ", row, " rows, the dataset has ", rows));
  }
  return out;
}

absl::StatusOr<DatasetManifest> ReadManifest(const std::string& dir) {
  if (!IsDir(dir) && IsDir(dir + ".partial")) {
    return absl::FailedPreconditionError(
        absl::StrCat("dataset '", dir, "' is not finished: '", dir,
                     ".partial' holds an interrupted collection; rerun the "
                     "same `mtdata collect` "
                     "command to resume it"));
  }
  if (!IsDir(dir)) {
    return absl::NotFoundError(
        absl::StrCat("dataset directory '", dir,
                     "' does not exist (collect it with `mtdata collect "
                     "TASK --out ",
                     dir, "`)"));
  }
  const std::string path = absl::StrCat(dir, "/", kManifestFile);
  auto text = ReadFile(path);
  if (!text.ok()) {
    if (IsDir(dir + ".partial")) {
      return absl::FailedPreconditionError(
          absl::StrCat("'", dir, "' has no ", kManifestFile, " and '", dir,
                       ".partial' exists: the collection was interrupted; "
                       "rerun the same `mtdata collect` "
                       "command to resume it"));
    }
    return absl::InvalidArgumentError(
        absl::StrCat("'", dir, "' is not an mtmarl dataset: ", kManifestFile,
                     " is missing"));
  }
  nlohmann::json j =
      nlohmann::json::parse(*text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded())
    return absl::InvalidArgumentError(path + ": not valid JSON");
  return DatasetManifest::FromJson(j, path);
}

absl::StatusOr<QualityFilter> ParseQualityFilter(const std::string& name) {
  if (name == "all") return QualityFilter::kAll;
  if (name == "low") return QualityFilter::kLow;
  if (name == "high") return QualityFilter::kHigh;
  return absl::InvalidArgumentError(absl::StrCat(
      "unknown quality filter '", name, "' (use all, low or high)"));
}

const char* QualityFilterName(QualityFilter filter) {
  switch (filter) {
    case QualityFilter::kAll:
      return "all";
    case QualityFilter::kLow:
      return "low";
    case QualityFilter::kHigh:
      return "high";
  }
  return "?";
}

bool RolloutInSubset(int rollout, int num_rollouts, QualityFilter filter) {
  const bool low = 3 * static_cast<int64_t>(rollout) <
                   2 * static_cast<int64_t>(num_rollouts);
  switch (filter) {
    case QualityFilter::kAll:
      return true;
    case QualityFilter::kLow:
      return low;
    case QualityFilter::kHigh:
      return !low;
  }
  return false;
}

// --------------------------------------------------------------- writer ---

absl::StatusOr<std::unique_ptr<DatasetWriter>> DatasetWriter::Create(
    const std::string& dir, const Layout& layout) {
  if (layout.num_agents <= 0 || layout.obs_dim <= 0 ||
      layout.num_actions <= 0) {
    return absl::InvalidArgumentError(
        "DatasetWriter: non-positive layout sizes");
  }
  auto w = std::unique_ptr<DatasetWriter>(new DatasetWriter());
  w->dir_ = dir;
  w->layout_ = layout;
  for (int f = 0; f < kNumFields; ++f) {
    ArrayMeta meta;
    meta.dtype = kFields[f].dtype;
    meta.compressor = layout.compressor;
    meta.level = layout.level;
    meta.shape = {0};
    for (int64_t d : InnerShape(static_cast<Field>(f), layout.num_agents,
                                layout.obs_dim, layout.num_actions)) {
      meta.shape.push_back(d);
    }
    meta.chunks = meta.shape;
    meta.chunks[0] =
        ChooseChunkRows(meta.row_bytes(), layout.chunk_target_bytes);
    ASSIGN_OR_RETURN(
        w->writers_[f],
        ArrayWriter::Create(absl::StrCat(dir, "/", kFields[f].name), meta));
  }
  return w;
}

absl::Status DatasetWriter::Append(
    int64_t n, const float* obs, const int32_t* actions, const uint8_t* legal,
    const float* rewards, const float* team_rewards, const uint8_t* terminated,
    const uint8_t* truncated, const int32_t* rollout) {
  const void* src[kNumFields] = {obs,          actions,    legal,     rewards,
                                 team_rewards, terminated, truncated, rollout};
  for (int f = 0; f < kNumFields; ++f)
    RETURN_IF_ERROR(writers_[f]->Append(src[f], n));
  return absl::OkStatus();
}

absl::StatusOr<nlohmann::json> DatasetWriter::Commit() {
  nlohmann::json state = nlohmann::json::object();
  for (int f = 0; f < kNumFields; ++f) {
    RETURN_IF_ERROR(writers_[f]->Flush());
    nlohmann::json hashes = nlohmann::json::object();
    // Only full chunks are final; the partial one is rewritten later.
    const int64_t full = writers_[f]->rows() / writers_[f]->meta().chunk_rows();
    for (const auto& [index, hex] : writers_[f]->chunk_hashes()) {
      if (index < full) hashes[std::to_string(index)] = hex;
    }
    state[kFields[f].name] = {{"rows", writers_[f]->rows()},
                              {"chunks", std::move(hashes)}};
  }
  return state;
}

absl::Status DatasetWriter::Restore(const nlohmann::json& state) {
  // Temp files of writes cut short by a crash are not part of the dataset.
  for (int f = 0; f < kNumFields; ++f) {
    std::error_code ec;
    for (const auto& entry : std::filesystem::directory_iterator(
             absl::StrCat(dir_, "/", kFields[f].name), ec)) {
      const std::string name = entry.path().filename().string();
      if (name.find(".tmp") != std::string::npos) {
        std::filesystem::remove(entry.path(), ec);
      }
    }
  }
  try {
    for (int f = 0; f < kNumFields; ++f) {
      const auto& s = state.at(kFields[f].name);
      std::map<int64_t, std::string> hashes;
      for (const auto& [k, v] : s.at("chunks").items()) {
        hashes[std::stoll(k)] = v.get<std::string>();
      }
      RETURN_IF_ERROR(
          writers_[f]->Restore(s.at("rows").get<int64_t>(), std::move(hashes)));
    }
  } catch (const std::exception& e) {
    return absl::DataLossError(
        absl::StrCat(dir_, ": corrupt resume state: ", e.what()));
  }
  return absl::OkStatus();
}

absl::Status DatasetWriter::Finish(DatasetManifest* manifest) {
  manifest->arrays.clear();
  manifest->chunk_sha256.clear();
  manifest->compressor = CompressorName(layout_.compressor);
  manifest->compression_level = layout_.level;
  manifest->timesteps = rows();
  for (int f = 0; f < kNumFields; ++f) {
    ArrayWriter& w = *writers_[f];
    nlohmann::json attrs = {{"_ARRAY_DIMENSIONS", Dims(static_cast<Field>(f))}};
    RETURN_IF_ERROR(w.Finish(attrs));
    manifest->arrays[kFields[f].name] = w.meta();
    for (const auto& [index, hex] : w.chunk_hashes()) {
      manifest->chunk_sha256[absl::StrCat(kFields[f].name, "/",
                                          w.meta().ChunkKey(index))] = hex;
    }
  }
  RETURN_IF_ERROR(WriteFileAtomic(dir_ + "/.zgroup", R"({"zarr_format": 2})"));
  nlohmann::json root = {{"mtmarl_format", kDatasetFormat},
                         {"format_version", kDatasetFormatVersion},
                         {"task", manifest->task},
                         {"seed", manifest->seed},
                         {"rollouts", manifest->rollouts},
                         {"episodes", manifest->episodes},
                         {"timesteps", manifest->timesteps},
                         {"reference_return", manifest->reference.mean}};
  RETURN_IF_ERROR(WriteFileAtomic(dir_ + "/.zattrs", root.dump(2)));
  manifest->metadata_sha256.clear();
  std::vector<std::string> metadata = {".zgroup", ".zattrs"};
  for (int f = 0; f < kNumFields; ++f) {
    for (const char* file : {"/.zarray", "/.zattrs"})
      metadata.push_back(kFields[f].name + std::string(file));
  }
  for (const std::string& rel : metadata) {
    ASSIGN_OR_RETURN(std::string text, ReadFile(dir_ + "/" + rel));
    manifest->metadata_sha256[rel] = Sha256Hex(text.data(), text.size());
  }
  return WriteFileAtomic(absl::StrCat(dir_, "/", kManifestFile),
                         manifest->ToJson().dump(1));
}

// --------------------------------------------------------------- reader ---

absl::StatusOr<std::unique_ptr<DatasetReader>> DatasetReader::Open(
    const std::string& dir) {
  ASSIGN_OR_RETURN(DatasetManifest manifest, ReadManifest(dir));
  auto r = std::unique_ptr<DatasetReader>(new DatasetReader());
  r->dir_ = dir;
  for (int f = 0; f < kNumFields; ++f) {
    const std::string name = kFields[f].name;
    const auto it = manifest.arrays.find(name);
    if (it == manifest.arrays.end()) {
      return absl::DataLossError(
          absl::StrCat(dir, ": manifest lists no array '", name, "'"));
    }
    const ArrayMeta& want = it->second;
    std::map<int64_t, std::string> expected;
    for (int64_t c = 0; c < want.num_chunks(); ++c) {
      const std::string key = absl::StrCat(name, "/", want.ChunkKey(c));
      auto h = manifest.chunk_sha256.find(key);
      if (h == manifest.chunk_sha256.end()) {
        return absl::DataLossError(
            absl::StrCat(dir, ": manifest has no sha256 for chunk ", key));
      }
      expected[c] = h->second;
    }
    auto reader =
        ArrayReader::Open(absl::StrCat(dir, "/", name), std::move(expected));
    if (!reader.ok()) {
      return absl::DataLossError(absl::StrCat(
          dir, ": array '", name, "' unreadable: ", reader.status().message()));
    }
    const ArrayMeta& got = (*reader)->meta();
    std::vector<int64_t> shape = {manifest.timesteps};
    for (int64_t d : InnerShape(static_cast<Field>(f), manifest.num_agents,
                                manifest.obs_dim, manifest.num_actions)) {
      shape.push_back(d);
    }
    if (got.shape != want.shape || got.chunks != want.chunks ||
        got.dtype != want.dtype || got.compressor != want.compressor ||
        got.shape != shape || got.dtype != kFields[f].dtype) {
      return absl::DataLossError(
          absl::StrCat(dir, "/", name,
                       "/.zarray disagrees with the manifest (shape, "
                       "chunks, dtype or compressor)"));
    }
    r->arrays_[f] = std::move(reader).value();
  }
  r->manifest_ = std::move(manifest);
  return r;
}

absl::Status DatasetReader::VerifyAll() const {
  std::vector<uint8_t> buf;
  for (int f = 0; f < kNumFields; ++f) {
    for (int64_t c = 0; c < arrays_[f]->meta().num_chunks(); ++c) {
      RETURN_IF_ERROR(arrays_[f]->ReadChunk(c, &buf));
    }
  }
  for (const auto& [rel, want] : manifest_.metadata_sha256) {
    const std::string path = dir_ + "/" + rel;
    auto text = ReadFile(path);
    if (!text.ok()) {
      return absl::DataLossError(absl::StrCat(
          path, ": metadata file unreadable: ", text.status().message()));
    }
    const std::string got = Sha256Hex(text->data(), text->size());
    if (got != want) {
      return absl::DataLossError(
          absl::StrCat(path, ": metadata file is corrupted (sha256 ", got,
                       ", manifest says ", want,
                       "); re-collect the dataset or fetch a good copy"));
    }
  }
  return absl::OkStatus();
}

}  // namespace mtmarl::data
