#include "worker/data/vault/vault.h"

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <functional>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "common/file_util.h"
#include "common/status_macros.h"
#include "worker/data/stats.h"

namespace mtmarl::data::vault {
namespace {

constexpr char kImportMarker[] = ".mtmarl_import_partial";
// Our extra metadata.json key: what a vault alone cannot carry.
constexpr char kMtmarlKey[] = "mtmarl";

std::string ShapeText(const std::vector<int64_t>& shape, size_t time_dim,
                      int64_t time) {
  std::vector<std::string> parts;
  for (size_t d = 0; d < shape.size(); ++d) {
    parts.push_back(d == time_dim && time >= 0 ? absl::StrCat(time)
                                               : absl::StrCat(shape[d]));
  }
  return absl::StrCat("(", absl::StrJoin(parts, ", "), ")");
}

// Leaf names of a metadata tree: keys joined by "." plus a trailing ".".
void LeafNames(const nlohmann::json& tree, const std::string& prefix,
               std::vector<std::string>* out) {
  for (auto it = tree.begin(); it != tree.end(); ++it) {
    const std::string name = prefix + it.key() + ".";
    if (it->is_object()) {
      LeafNames(*it, name, out);
    } else {
      out->push_back(name);
    }
  }
}

int64_t Product(const std::vector<int64_t>& v, size_t from) {
  int64_t p = 1;
  for (size_t i = from; i < v.size(); ++i) p *= v[i];
  return p;
}

// Converts `n` items of zarr dtype (kind, size) at `src` to double.
double ItemAsDouble(const ZarrArray& a, const uint8_t* p) {
  switch (a.kind) {
    case 'f':
      if (a.item_size == 4) {
        float f;
        std::memcpy(&f, p, 4);
        return f;
      } else {
        double d;
        std::memcpy(&d, p, 8);
        return d;
      }
    case 'b':
      return *p != 0 ? 1.0 : 0.0;
    case 'u': {
      uint64_t v = 0;
      std::memcpy(&v, p, static_cast<size_t>(a.item_size));
      return static_cast<double>(v);
    }
    default: {
      int64_t v = 0;
      std::memcpy(&v, p, static_cast<size_t>(a.item_size));
      const int shift = 64 - 8 * a.item_size;
      if (shift > 0) v = (v << shift) >> shift;  // sign-extend
      return static_cast<double>(v);
    }
  }
}

// One leaf read as doubles, block by block.
struct LeafBlock {
  const ZarrArray* array = nullptr;
  std::string name;
  int64_t row_items = 0;
  std::vector<uint8_t> raw;
  std::vector<double> values;
};

absl::Status ReadBlock(VaultReader& reader, LeafBlock& leaf, int64_t b,
                       int64_t t0, int64_t n) {
  leaf.raw.resize(
      static_cast<size_t>(n * leaf.row_items * leaf.array->item_size));
  RETURN_IF_ERROR(reader.ReadRows(leaf.name, b, t0, n, leaf.raw.data()));
  leaf.values.resize(static_cast<size_t>(n * leaf.row_items));
  for (size_t i = 0; i < leaf.values.size(); ++i) {
    leaf.values[i] = ItemAsDouble(
        *leaf.array,
        leaf.raw.data() + i * static_cast<size_t>(leaf.array->item_size));
  }
  return absl::OkStatus();
}

}  // namespace

// ---------------------------------------------------------------- reader

absl::StatusOr<std::unique_ptr<VaultReader>> VaultReader::Open(
    const std::string& dir, Options options) {
  auto r = std::unique_ptr<VaultReader>(new VaultReader());
  r->dir_ = dir;
  r->options_ = options;
  const std::string meta_path = dir + "/metadata.json";
  auto text = ReadFile(meta_path);
  if (!text.ok()) {
    return absl::NotFoundError(absl::StrCat(
        dir, ": no metadata.json, so not a Flashbax vault uid folder"));
  }
  r->metadata_ = nlohmann::json::parse(*text, nullptr, false);
  if (r->metadata_.is_discarded() || !r->metadata_.is_object()) {
    return absl::DataLossError(absl::StrCat(meta_path, ": not valid JSON"));
  }
  if (!r->metadata_.contains("version") ||
      !r->metadata_["version"].is_number()) {
    return absl::InvalidArgumentError(
        absl::StrCat(meta_path, ": no numeric 'version'"));
  }
  r->version_ = r->metadata_["version"].get<double>();
  const double major = std::floor(r->version_);
  if (major != 0 && major != 1) {
    return absl::InvalidArgumentError(
        absl::StrCat(meta_path, ": vault version ", r->version_,
                     " is not supported (0.1, 1.0, 1.1 and 1.2 are)"));
  }
  ASSIGN_OR_RETURN(r->db_, OcdbtReader::Open(dir));

  std::vector<std::string> names;
  if (r->metadata_.contains("structure_shape") &&
      r->metadata_["structure_shape"].is_object()) {
    LeafNames(r->metadata_["structure_shape"], "", &names);
  } else {
    for (const auto& [key, value] : r->db_->entries()) {
      const size_t slash = key.rfind("/.zarray");
      if (slash != std::string::npos && slash + 8 == key.size() &&
          key.substr(0, slash) != "vault_index") {
        names.push_back(key.substr(0, slash));
      }
    }
  }
  int64_t batch = -1;
  for (const std::string& name : names) {
    const std::string key = name + "/.zarray";
    auto bytes = r->db_->Get(key);
    if (absl::IsNotFound(bytes.status())) {
      return absl::DataLossError(absl::StrCat(
          dir, ": leaf '", name, "' of metadata.json has no key '", key, "'"));
    }
    if (!bytes.ok()) return bytes.status();
    ASSIGN_OR_RETURN(ZarrArray a, ZarrArray::Parse(*bytes, dir + ": " + key));
    if (a.shape.size() < 2) {
      return absl::InvalidArgumentError(
          absl::StrCat(dir, ": ", key, ": rank ", a.shape.size(),
                       " (a vault leaf is [batch, time, ...])"));
    }
    if (batch >= 0 && a.shape[0] != batch) {
      return absl::InvalidArgumentError(
          absl::StrCat(dir, ": leaves disagree on the batch size"));
    }
    batch = a.shape[0];
    r->leaves_.emplace(name, std::move(a));
  }
  if (r->leaves_.empty()) {
    return absl::InvalidArgumentError(
        absl::StrCat(dir, ": the vault has no leaf"));
  }

  // vault_index: int32 shape (1,), the valid length of the time axis.
  auto index_meta = r->db_->Get("vault_index/.zarray");
  if (!index_meta.ok()) {
    return absl::DataLossError(
        absl::StrCat(dir, ": key 'vault_index/.zarray' is missing (",
                     index_meta.status().message(), ")"));
  }
  ASSIGN_OR_RETURN(
      ZarrArray ia,
      ZarrArray::Parse(*index_meta, dir + ": vault_index/.zarray"));
  if (ia.shape != std::vector<int64_t>{1} || ia.kind != 'i') {
    return absl::InvalidArgumentError(absl::StrCat(
        dir, ": vault_index is not an integer array of shape (1,)"));
  }
  const std::string index_key = "vault_index/" + ia.ChunkKey({0});
  auto index_bytes = r->db_->Get(index_key);
  if (!index_bytes.ok()) {
    return absl::DataLossError(
        absl::StrCat(dir, ": key '", index_key, "' is missing or unreadable (",
                     index_bytes.status().message(), ")"));
  }
  ASSIGN_OR_RETURN(
      std::string index_raw,
      DecodeZarrChunk(ia, *index_bytes,
                      absl::StrCat(dir, ": key '", index_key, "'")));
  r->length_ = static_cast<int64_t>(
      ItemAsDouble(ia, reinterpret_cast<const uint8_t*>(index_raw.data())));
  for (const auto& [name, a] : r->leaves_) {
    if (r->length_ < 0 || r->length_ > a.shape[1]) {
      return absl::DataLossError(absl::StrCat(dir, ": vault_index ", r->length_,
                                              " outside the time axis of '",
                                              name, "' (", a.shape[1], ")"));
    }
  }
  return r;
}

absl::StatusOr<const std::string*> VaultReader::Chunk(
    const std::string& leaf, const ZarrArray& a,
    const std::vector<int64_t>& index) {
  const std::string key = leaf + "/" + a.ChunkKey(index);
  auto& slot = cache_[leaf];
  if (slot.first == key) return &slot.second;
  const std::string where = absl::StrCat(dir_, ": key '", key, "'");
  auto it = db_->entries().find(key);
  if (it == db_->entries().end()) {
    if (!options_.allow_missing_chunks) {
      return absl::DataLossError(absl::StrCat(
          where, " (chunk of leaf '", leaf,
          "') is missing; --allow-missing-chunks reads it as fill_value"));
    }
    slot = {key, a.FillChunk()};
    return &slot.second;
  }
  ASSIGN_OR_RETURN(std::string stored, db_->Read(it->second, key));
  ASSIGN_OR_RETURN(std::string raw, DecodeZarrChunk(a, stored, where));
  slot = {key, std::move(raw)};
  return &slot.second;
}

absl::Status VaultReader::ReadRows(const std::string& leaf, int64_t b,
                                   int64_t t0, int64_t n, void* dst) {
  auto found = leaves_.find(leaf);
  if (found == leaves_.end()) {
    return absl::NotFoundError(absl::StrCat(dir_, ": no leaf '", leaf, "'"));
  }
  const ZarrArray& a = found->second;
  if (b < 0 || b >= a.shape[0] || t0 < 0 || n < 0 || t0 + n > a.shape[1]) {
    return absl::OutOfRangeError(
        absl::StrCat(dir_, ": rows out of range of '", leaf, "'"));
  }
  const size_t rank = a.shape.size();
  const size_t item = static_cast<size_t>(a.item_size);
  const int64_t row_items = Product(a.shape, 2);
  // Strides (in items) inside a decoded chunk and inside one output row
  // block [n, shape[2], ...].
  std::vector<int64_t> cstride(rank, 1), out_stride(rank, 1);
  for (size_t d = rank - 1; d > 0; --d)
    cstride[d - 1] = cstride[d] * a.chunks[d];
  for (size_t d = rank - 1; d > 2; --d)
    out_stride[d - 1] = out_stride[d] * a.shape[d];
  uint8_t* out = static_cast<uint8_t*>(dst);
  std::vector<int64_t> index(rank, 0);
  index[0] = b / a.chunks[0];
  const int64_t bin = b % a.chunks[0];
  for (int64_t tc = t0 / a.chunks[1]; tc * a.chunks[1] < t0 + n; ++tc) {
    index[1] = tc;
    const int64_t lo = std::max(t0, tc * a.chunks[1]);
    const int64_t hi = std::min(t0 + n, (tc + 1) * a.chunks[1]);
    // Every combination of inner chunk indices (normally just one).
    std::function<absl::Status(size_t)> inner = [&](size_t d) -> absl::Status {
      if (d < rank) {
        for (int64_t c = 0; c < a.grid(d); ++c) {
          index[d] = c;
          RETURN_IF_ERROR(inner(d + 1));
        }
        return absl::OkStatus();
      }
      ASSIGN_OR_RETURN(const std::string* chunk, Chunk(leaf, a, index));
      const uint8_t* src = reinterpret_cast<const uint8_t*>(chunk->data());
      // Copy runs along the last dimension for every (t, inner...) point.
      std::vector<int64_t> pos(rank, 0);
      std::function<void(size_t, int64_t, int64_t)> copy =
          [&](size_t dd, int64_t soff, int64_t ooff) {
            const int64_t start = index[dd] * a.chunks[dd];
            const int64_t end = std::min(a.shape[dd], start + a.chunks[dd]);
            if (dd + 1 == rank) {
              std::memcpy(out + static_cast<size_t>(ooff + start) * item,
                          src + static_cast<size_t>(soff) * item,
                          static_cast<size_t>(end - start) * item);
              return;
            }
            for (int64_t x = start; x < end; ++x) {
              copy(dd + 1, soff + (x - start) * cstride[dd],
                   ooff + x * out_stride[dd]);
            }
          };
      for (int64_t t = lo; t < hi; ++t) {
        const int64_t soff =
            bin * cstride[0] + (t - tc * a.chunks[1]) * cstride[1];
        const int64_t ooff = (t - t0) * row_items;
        if (rank == 2) {
          std::memcpy(out + static_cast<size_t>(ooff) * item,
                      src + static_cast<size_t>(soff) * item, item);
        } else {
          copy(2, soff, ooff);
        }
      }
      return absl::OkStatus();
    };
    RETURN_IF_ERROR(inner(2));
  }
  return absl::OkStatus();
}

// ---------------------------------------------------------------- import

namespace {

struct FieldLeaves {
  LeafBlock obs, actions, rewards, terminals, truncations, legals, team,
      rollout;
  bool has_legals = false, has_team = false, has_rollout = false;
};

absl::Status CheckShape(const std::string& vault, const LeafBlock& leaf,
                        const std::vector<std::vector<int64_t>>& accepted,
                        int64_t length, const std::string& task) {
  const std::vector<int64_t>& s = leaf.array->shape;
  for (const auto& rest : accepted) {
    if (s.size() == rest.size() + 2 &&
        std::equal(rest.begin(), rest.end(), s.begin() + 2)) {
      return absl::OkStatus();
    }
  }
  std::vector<int64_t> want = {s[0], length};
  want.insert(want.end(), accepted[0].begin(), accepted[0].end());
  return absl::InvalidArgumentError(absl::StrCat(
      vault, ": leaf '", leaf.name, "' has shape ", ShapeText(s, 1, length),
      " but task ", task, " needs ", ShapeText(want, 1, length)));
}

}  // namespace

absl::StatusOr<ImportSummary> ImportVault(const ImportVaultConfig& config) {
  const std::string task_name =
      config.task.find('/') != std::string::npos
          ? config.task
          : absl::StrCat(config.env, "/", config.task);
  if (!config.env.empty() && task_name.rfind(config.env + "/", 0) != 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        "import-vault: task ", task_name, " is not of env ", config.env));
  }
  TaskResolver resolve =
      config.resolve_task ? config.resolve_task : RegistryTaskResolver();
  ASSIGN_OR_RETURN(const envs::Task* task, resolve(task_name));
  const envs::EnvSpec& spec = task->spec;
  const int N = spec.num_agents, O = spec.obs_dim, A = spec.num_actions;
  if (config.out_dir.empty()) {
    return absl::InvalidArgumentError("import-vault: no output directory");
  }
  const std::string out = config.out_dir, partial = out + ".partial";
  if (std::filesystem::exists(out)) {
    return absl::AlreadyExistsError(
        absl::StrCat("import-vault: '", out, "' already exists"));
  }
  if (std::filesystem::exists(partial) &&
      !std::filesystem::exists(partial + "/" + kImportMarker)) {
    return absl::FailedPreconditionError(
        absl::StrCat("import-vault: '", partial,
                     "' exists and is not an unfinished import"));
  }
  VaultReader::Options ro;
  ro.allow_missing_chunks = config.allow_missing_chunks;
  ASSIGN_OR_RETURN(auto reader, VaultReader::Open(config.vault_dir, ro));
  const std::string& vdir = config.vault_dir;
  const int64_t T = reader->length();

  FieldLeaves f;
  auto bind = [&](LeafBlock& leaf, const std::string& name,
                  bool required) -> absl::StatusOr<bool> {
    auto it = reader->leaves().find(name);
    if (it == reader->leaves().end()) {
      if (!required) return false;
      std::vector<std::string> have;
      for (const auto& [n, a] : reader->leaves()) have.push_back(n);
      return absl::InvalidArgumentError(absl::StrCat(
          vdir, ": no leaf '", name, "' (leaves: ", absl::StrJoin(have, " "),
          "); an OG-MARL vault has observations, actions, rewards, "
          "terminals, truncations and infos.legals"));
    }
    leaf.array = &it->second;
    leaf.name = name;
    leaf.row_items = Product(it->second.shape, 2);
    return true;
  };
  ASSIGN_OR_RETURN(bool ok, bind(f.obs, "observations.", true));
  ASSIGN_OR_RETURN(ok, bind(f.actions, "actions.", true));
  ASSIGN_OR_RETURN(ok, bind(f.rewards, "rewards.", true));
  ASSIGN_OR_RETURN(ok, bind(f.terminals, "terminals.", true));
  ASSIGN_OR_RETURN(ok, bind(f.truncations, "truncations.", true));
  ASSIGN_OR_RETURN(f.has_legals, bind(f.legals, "infos.legals.", false));
  ASSIGN_OR_RETURN(f.has_team, bind(f.team, "infos.team_rewards.", false));
  ASSIGN_OR_RETURN(f.has_rollout, bind(f.rollout, "infos.rollout.", false));
  static_cast<void>(ok);
  RETURN_IF_ERROR(CheckShape(vdir, f.obs, {{N, O}}, T, task_name));
  RETURN_IF_ERROR(CheckShape(vdir, f.actions, {{N}, {N, 1}}, T, task_name));
  RETURN_IF_ERROR(CheckShape(vdir, f.rewards, {{N}}, T, task_name));
  RETURN_IF_ERROR(CheckShape(vdir, f.terminals, {{N}, {}}, T, task_name));
  RETURN_IF_ERROR(CheckShape(vdir, f.truncations, {{N}, {}}, T, task_name));
  if (f.has_legals)
    RETURN_IF_ERROR(CheckShape(vdir, f.legals, {{N, A}}, T, task_name));
  if (f.has_team) RETURN_IF_ERROR(CheckShape(vdir, f.team, {{}}, T, task_name));
  if (f.has_rollout)
    RETURN_IF_ERROR(CheckShape(vdir, f.rollout, {{}}, T, task_name));
  const int64_t B = f.obs.array->shape[0];

  // Pass 1: episode ends (any agent's flag), to keep complete episodes only,
  // and the rollout column's consistency.
  constexpr int64_t kBlock = 4096;
  std::vector<int64_t> kept(static_cast<size_t>(B), 0);
  int64_t last_rollout = 0;
  for (int64_t b = 0; b < B; ++b) {
    bool open = false;
    for (int64_t t0 = 0; t0 < T; t0 += kBlock) {
      const int64_t n = std::min(kBlock, T - t0);
      RETURN_IF_ERROR(ReadBlock(*reader, f.terminals, b, t0, n));
      RETURN_IF_ERROR(ReadBlock(*reader, f.truncations, b, t0, n));
      if (f.has_rollout)
        RETURN_IF_ERROR(ReadBlock(*reader, f.rollout, b, t0, n));
      for (int64_t i = 0; i < n; ++i) {
        if (f.has_rollout) {
          const double j = f.rollout.values[static_cast<size_t>(i)];
          if (j != std::floor(j) || j < last_rollout || j > last_rollout + 1 ||
              (j != last_rollout && open)) {
            return absl::InvalidArgumentError(
                absl::StrCat(vdir,
                             ": leaf 'infos.rollout.' must count up by one at "
                             "episode boundaries (row ",
                             t0 + i, " of batch ", b, ")"));
          }
          last_rollout = static_cast<int64_t>(j);
        }
        bool end = false;
        for (int64_t k = 0; k < f.terminals.row_items; ++k)
          end |=
              f.terminals
                  .values[static_cast<size_t>(i * f.terminals.row_items + k)] !=
              0;
        for (int64_t k = 0; k < f.truncations.row_items; ++k)
          end |= f.truncations.values[static_cast<size_t>(
                     i * f.truncations.row_items + k)] != 0;
        open = !end;
        if (end) kept[static_cast<size_t>(b)] = t0 + i + 1;
      }
    }
  }
  int64_t total_kept = 0;
  for (int64_t k : kept) total_kept += k;
  if (total_kept == 0) {
    return absl::InvalidArgumentError(absl::StrCat(
        vdir, ": the vault holds no complete episode (", T, " steps)"));
  }

  // From here on everything is written under `partial`, removed on error.
  RETURN_IF_ERROR(RemoveAll(partial));
  RETURN_IF_ERROR(MakeDirs(partial));
  RETURN_IF_ERROR(WriteFileAtomic(partial + "/" + kImportMarker, vdir));
  auto write = [&]() -> absl::StatusOr<ImportSummary> {
    DatasetWriter::Layout layout;
    layout.num_agents = N;
    layout.obs_dim = O;
    layout.num_actions = A;
    layout.compressor = config.compressor;
    layout.level = config.compression_level;
    ASSIGN_OR_RETURN(auto writer, DatasetWriter::Create(partial, layout));
    std::vector<float> obs, rewards, team;
    std::vector<int32_t> actions, rollout;
    std::vector<uint8_t> legal, term, trunc;
    std::vector<std::vector<double>> returns;
    std::vector<int64_t> first_row, steps;
    double ret = 0;
    for (int64_t b = 0; b < B; ++b) {
      const int64_t Tb = kept[static_cast<size_t>(b)];
      for (int64_t t0 = 0; t0 < Tb; t0 += kBlock) {
        const int64_t n = std::min(kBlock, Tb - t0);
        for (LeafBlock* l :
             {&f.obs, &f.actions, &f.rewards, &f.terminals, &f.truncations}) {
          RETURN_IF_ERROR(ReadBlock(*reader, *l, b, t0, n));
        }
        if (f.has_legals)
          RETURN_IF_ERROR(ReadBlock(*reader, f.legals, b, t0, n));
        if (f.has_team) RETURN_IF_ERROR(ReadBlock(*reader, f.team, b, t0, n));
        if (f.has_rollout)
          RETURN_IF_ERROR(ReadBlock(*reader, f.rollout, b, t0, n));
        const size_t rows = static_cast<size_t>(n);
        obs.resize(rows * N * O);
        for (size_t i = 0; i < obs.size(); ++i)
          obs[i] = static_cast<float>(f.obs.values[i]);
        actions.resize(rows * N);
        for (size_t i = 0; i < actions.size(); ++i) {
          const double a = f.actions.values[i];
          if (a != std::floor(a) || a < 0 || a >= A) {
            return absl::InvalidArgumentError(
                absl::StrCat(vdir, ": leaf 'actions.' holds ", a, " at row ",
                             t0 + static_cast<int64_t>(i) / N, " of batch ", b,
                             ", outside the task's ", A, " actions"));
          }
          actions[i] = static_cast<int32_t>(a);
        }
        rewards.resize(rows * N);
        for (size_t i = 0; i < rewards.size(); ++i)
          rewards[i] = static_cast<float>(f.rewards.values[i]);
        legal.assign(rows * N * A, 1);
        if (f.has_legals) {
          for (size_t i = 0; i < legal.size(); ++i)
            legal[i] = f.legals.values[i] != 0 ? 1 : 0;
        }
        team.resize(rows);
        term.resize(rows);
        trunc.resize(rows);
        rollout.resize(rows);
        for (size_t t = 0; t < rows; ++t) {
          if (f.has_team) {
            team[t] = static_cast<float>(f.team.values[t]);
          } else {
            // OG-MARL replicates the team reward to every agent.
            double s = 0;
            for (int i = 0; i < N; ++i) s += f.rewards.values[t * N + i];
            team[t] = static_cast<float>(s / N);
          }
          bool te = false, tr = false;
          for (int64_t k = 0; k < f.terminals.row_items; ++k)
            te |= f.terminals.values[t * f.terminals.row_items + k] != 0;
          for (int64_t k = 0; k < f.truncations.row_items; ++k)
            tr |= f.truncations.values[t * f.truncations.row_items + k] != 0;
          term[t] = te ? 1 : 0;
          trunc[t] = (tr && !te) ? 1 : 0;
          rollout[t] =
              f.has_rollout ? static_cast<int32_t>(f.rollout.values[t]) : 0;
          const size_t j = static_cast<size_t>(rollout[t]);
          if (j >= returns.size()) {
            returns.resize(j + 1);
            first_row.resize(j + 1, writer->rows() + static_cast<int64_t>(t));
            steps.resize(j + 1, 0);
          }
          ++steps[j];
          ret += team[t];
          if (te || tr) {
            returns[j].push_back(ret);
            ret = 0;
          }
        }
        RETURN_IF_ERROR(writer->Append(
            n, obs.data(), actions.data(), legal.data(), rewards.data(),
            team.data(), term.data(), trunc.data(), rollout.data()));
      }
    }

    DatasetManifest m;
    m.task = task->name;
    m.family = task->family;
    m.task_config = task->config;
    m.num_agents = N;
    m.obs_dim = O;
    m.num_actions = A;
    m.time_limit = spec.time_limit;
    m.rollouts = static_cast<int>(returns.size());
    const nlohmann::json& meta = reader->metadata();
    const nlohmann::json ours =
        meta.contains(kMtmarlKey) && meta[kMtmarlKey].is_object() &&
                meta[kMtmarlKey].value("task", "") == task->name
            ? meta[kMtmarlKey]
            : nlohmann::json::object();
    m.seed = ours.value("seed", uint64_t{0});
    m.episodes_per_rollout = ours.value("episodes_per_rollout", 0);
    m.quality_schedule = ours.value(
        "quality_schedule",
        nlohmann::json{{"kind", "imported"},
                       {"note", "behaviour quality unknown (from a vault)"}});
    const nlohmann::json quality =
        ours.value("checkpoint_quality", nlohmann::json::array());
    for (size_t j = 0; j < returns.size(); ++j) {
      if (returns[j].empty()) {
        return absl::InvalidArgumentError(
            absl::StrCat(vdir, ": rollout ", j, " holds no complete episode"));
      }
      CheckpointStats cp;
      cp.rollout = static_cast<int>(j);
      cp.quality = j < quality.size() && quality[j].is_number()
                       ? quality[j].get<double>()
                       : 1.0;
      cp.episodes = static_cast<int64_t>(returns[j].size());
      cp.timesteps = steps[j];
      cp.first_row = first_row[j];
      const ReturnSummary s = Summarise(returns[j], steps[j], 0.0);
      cp.return_mean = s.mean;
      cp.return_std = s.std;
      cp.return_min = s.min;
      cp.return_max = s.max;
      m.episodes += cp.episodes;
      m.checkpoints.push_back(cp);
    }
    if (ours.contains("reference") && ours["reference"].is_object()) {
      const nlohmann::json& r = ours["reference"];
      m.reference.mean = r.value("mean", 0.0);
      m.reference.std = r.value("std", 0.0);
      m.reference.episodes = r.value("episodes", 0);
      m.reference.seed = r.value("seed", uint64_t{0});
      m.reference.policy = r.value("policy", std::string("expert"));
    } else if (config.reference_episodes > 0 && task->make_expert &&
               task->make_env) {
      ASSIGN_OR_RETURN(
          m.reference,
          ComputeReferenceReturn(*task, kReferenceSeed,
                                 config.reference_episodes, config.threads));
    } else {
      m.reference.policy = "none";
    }
    m.collection = {{"tool", "mtdata import-vault"},
                    {"vault", vdir},
                    {"vault_version", reader->version()},
                    {"vault_index", T},
                    {"vault_batch", B},
                    {"dropped_rows", B * T - total_kept},
                    {"manifest", reader->db().manifest_file()}};
    RETURN_IF_ERROR(writer->Finish(&m));
    RETURN_IF_ERROR(SyncFilesystem(partial));
    ImportSummary s;
    s.manifest = std::move(m);
    s.vault_version = reader->version();
    s.vault_rows = B * T;
    s.dropped_rows = B * T - total_kept;
    return s;
  };
  absl::StatusOr<ImportSummary> s = write();
  if (s.ok() && std::filesystem::exists(out)) {
    s = absl::AlreadyExistsError(
        absl::StrCat("import-vault: '", out, "' appeared during the import"));
  }
  if (s.ok()) {
    std::error_code ec;
    std::filesystem::remove(partial + "/" + kImportMarker, ec);
    if (std::rename(partial.c_str(), out.c_str()) != 0) {
      s = absl::InternalError(absl::StrCat("import-vault: cannot rename '",
                                           partial, "' to '", out,
                                           "': ", std::strerror(errno)));
    }
  }
  if (!s.ok()) {
    RemoveAll(partial).IgnoreError();
    return s.status();
  }
  s->out_dir = out;
  ASSIGN_OR_RETURN(std::string manifest_text,
                   ReadFile(out + "/" + kManifestFile));
  s->manifest_sha256 = Sha256Hex(manifest_text.data(), manifest_text.size());
  return s;
}

// ---------------------------------------------------------------- export

namespace {

// One exported leaf: its zarr array (shape [1, 10^13, rest...]) and a
// function filling rows [t0, t0 + n) of the raw chunk.
struct ExportLeaf {
  std::string name;  // "observations."
  std::vector<int64_t> rest;
  std::string dtype;  // "<f4" / "<i4"
  std::string numpy;  // "float32" / "int32"
  std::function<absl::Status(int64_t t0, int64_t n, uint8_t* dst)> fill;
};

void SetTree(nlohmann::json* tree, const std::string& leaf,
             const nlohmann::json& value) {
  std::vector<std::string> parts;
  std::string cur;
  for (char c : leaf) {
    if (c == '.') {
      parts.push_back(cur);
      cur.clear();
    } else {
      cur.push_back(c);
    }
  }
  nlohmann::json* node = tree;
  for (size_t i = 0; i + 1 < parts.size(); ++i) node = &(*node)[parts[i]];
  (*node)[parts.back()] = value;
}

}  // namespace

absl::Status ExportVault(const ExportVaultConfig& config) {
  ASSIGN_OR_RETURN(auto ds, DatasetReader::Open(config.dataset_dir));
  RETURN_IF_ERROR(ds->VerifyAll());
  const DatasetManifest& m = ds->manifest();
  const int64_t T = m.timesteps;
  const int N = m.num_agents, O = m.obs_dim, A = m.num_actions;
  const std::string out = config.out_dir, partial = out + ".partial";
  if (std::filesystem::exists(out)) {
    return absl::AlreadyExistsError(
        absl::StrCat("export-vault: '", out, "' already exists"));
  }
  RETURN_IF_ERROR(RemoveAll(partial));

  auto read_f32 = [&](Field field, int64_t t0, int64_t n, int64_t items,
                      uint8_t* dst) {
    static_cast<void>(items);
    return ds->array(field).ReadRows(t0, n, dst);
  };
  std::vector<uint8_t> scratch;
  // Bool / per-step flags widened to float32 0/1 (replicated to agents).
  auto flags = [&](Field field, int64_t t0, int64_t n, int64_t per_row,
                   int64_t replicate, uint8_t* dst) -> absl::Status {
    scratch.resize(static_cast<size_t>(n * per_row));
    RETURN_IF_ERROR(ds->array(field).ReadRows(t0, n, scratch.data()));
    float* f = reinterpret_cast<float*>(dst);
    for (int64_t i = 0; i < n * per_row; ++i)
      for (int64_t r = 0; r < replicate; ++r)
        f[i * replicate + r] = scratch[static_cast<size_t>(i)] ? 1.f : 0.f;
    return absl::OkStatus();
  };
  std::vector<ExportLeaf> leaves = {
      {"observations.",
       {N, O},
       "<f4",
       "float32",
       [&](int64_t t0, int64_t n, uint8_t* d) {
         return read_f32(kObservations, t0, n, N * O, d);
       }},
      {"actions.",
       {N},
       "<i4",
       "int32",
       [&](int64_t t0, int64_t n, uint8_t* d) {
         return read_f32(kActions, t0, n, N, d);
       }},
      {"rewards.",
       {N},
       "<f4",
       "float32",
       [&](int64_t t0, int64_t n, uint8_t* d) {
         return read_f32(kRewards, t0, n, N, d);
       }},
      {"terminals.",
       {N},
       "<f4",
       "float32",
       [&](int64_t t0, int64_t n, uint8_t* d) {
         return flags(kTerminated, t0, n, 1, N, d);
       }},
      {"truncations.",
       {N},
       "<f4",
       "float32",
       [&](int64_t t0, int64_t n, uint8_t* d) {
         return flags(kTruncated, t0, n, 1, N, d);
       }},
      {"infos.legals.",
       {N, A},
       "<f4",
       "float32",
       [&](int64_t t0, int64_t n, uint8_t* d) {
         return flags(kLegal, t0, n, N * A, 1, d);
       }},
      {"infos.team_rewards.",
       {},
       "<f4",
       "float32",
       [&](int64_t t0, int64_t n, uint8_t* d) {
         return read_f32(kTeamRewards, t0, n, 1, d);
       }},
      {"infos.rollout.",
       {},
       "<i4",
       "int32",
       [&](int64_t t0, int64_t n, uint8_t* d) {
         return read_f32(kRollout, t0, n, 1, d);
       }},
  };

  auto write = [&]() -> absl::Status {
    OcdbtWriter::Options wo;
    wo.zstd_nodes = config.zstd_nodes;
    wo.numbered_manifest = config.numbered_manifest;
    wo.max_leaf_entries = config.max_leaf_entries;
    ASSIGN_OR_RETURN(auto db, OcdbtWriter::Create(partial, wo));
    nlohmann::json shapes = nlohmann::json::object();
    nlohmann::json dtypes = nlohmann::json::object();
    for (const ExportLeaf& leaf : leaves) {
      ZarrArray a;
      a.shape = {1, kTimeAxisMaxLength};
      a.shape.insert(a.shape.end(), leaf.rest.begin(), leaf.rest.end());
      const int64_t row = Product(a.shape, 2);
      // About 2^20 items per chunk, as tensorstore chooses.
      const int64_t ct = std::max<int64_t>(1, (int64_t{1} << 20) / row);
      a.chunks = {1, ct};
      a.chunks.insert(a.chunks.end(), leaf.rest.begin(), leaf.rest.end());
      a.dtype = leaf.dtype;
      a.kind = leaf.dtype[1];
      a.item_size = 4;
      a.compressor.id = ZarrCompressor::Id::kGzip;
      a.compressor.level = config.gzip_level;
      RETURN_IF_ERROR(db->Put(leaf.name + "/.zarray", a.ToJson().dump()));
      std::string raw;
      for (int64_t c = 0; c * ct < T; ++c) {
        const int64_t n = std::min(ct, T - c * ct);
        raw.assign(static_cast<size_t>(a.chunk_bytes()), '\0');
        RETURN_IF_ERROR(
            leaf.fill(c * ct, n, reinterpret_cast<uint8_t*>(raw.data())));
        std::vector<int64_t> index(a.shape.size(), 0);
        index[1] = c;
        ASSIGN_OR_RETURN(std::string stored, EncodeZarrChunk(a, raw));
        RETURN_IF_ERROR(db->Put(leaf.name + "/" + a.ChunkKey(index), stored));
      }
      std::vector<int64_t> shape = {1, T};
      shape.insert(shape.end(), leaf.rest.begin(), leaf.rest.end());
      SetTree(&shapes, leaf.name, ShapeText(shape, 1, -1));
      SetTree(&dtypes, leaf.name, leaf.numpy);
    }
    ZarrArray index;
    index.shape = {1};
    index.chunks = {1};
    index.dtype = "<i4";
    index.kind = 'i';
    index.item_size = 4;
    index.compressor.id = ZarrCompressor::Id::kBlosc;  // tensorstore default
    RETURN_IF_ERROR(db->Put("vault_index/.zarray", index.ToJson().dump()));
    const int32_t length = static_cast<int32_t>(T);
    ASSIGN_OR_RETURN(
        std::string stored,
        EncodeZarrChunk(index, absl::string_view(
                                   reinterpret_cast<const char*>(&length), 4)));
    RETURN_IF_ERROR(db->Put("vault_index/0", stored));
    RETURN_IF_ERROR(db->Finish());

    nlohmann::json quality = nlohmann::json::array();
    for (const CheckpointStats& c : m.checkpoints) quality.push_back(c.quality);
    nlohmann::json meta = {{"version", kExportVaultVersion},
                           {"structure_shape", shapes},
                           {"structure_dtype", dtypes},
                           {kMtmarlKey,
                            {{"task", m.task},
                             {"seed", m.seed},
                             {"episodes_per_rollout", m.episodes_per_rollout},
                             {"quality_schedule", m.quality_schedule},
                             {"checkpoint_quality", quality},
                             {"reference",
                              {{"mean", m.reference.mean},
                               {"std", m.reference.std},
                               {"episodes", m.reference.episodes},
                               {"seed", m.reference.seed},
                               {"policy", m.reference.policy}}},
                             {"exported_from", config.dataset_dir}}}};
    RETURN_IF_ERROR(WriteFileAtomic(partial + "/metadata.json", meta.dump()));
    RETURN_IF_ERROR(SyncFilesystem(partial));
    if (std::filesystem::exists(out)) {
      return absl::AlreadyExistsError(
          absl::StrCat("export-vault: '", out, "' appeared during the export"));
    }
    if (std::rename(partial.c_str(), out.c_str()) != 0) {
      return absl::InternalError(absl::StrCat("export-vault: cannot rename '",
                                              partial, "' to '", out,
                                              "': ", std::strerror(errno)));
    }
    return absl::OkStatus();
  };
  absl::Status st = write();
  if (!st.ok()) RemoveAll(partial).IgnoreError();
  return st;
}

}  // namespace mtmarl::data::vault
