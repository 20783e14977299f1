// Tests of vault import / export: the round trip import(export(d)) == d,
// OG-MARL-style vaults of every flashbax version (hand-built with the
// writer: blosc or gzip leaves, several chunks, batch > 1, an unfinished
// last episode), shape refusals, and damaged input (truncated file, wrong
// CRC, missing chunk, corrupt chunk) giving DATA_LOSS with nothing written.
#include "worker/data/vault/vault.h"

#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <string>
#include <vector>

#include "common/file_util.h"
#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "worker/data/stats.h"
#include "worker/data/test_tasks_for_test.h"

namespace mtmarl::data::vault {
namespace {

using ::mtmarl::testing::StatusIs;
using ::testing::AllOf;
using ::testing::HasSubstr;
namespace fs = std::filesystem;

class VaultTest : public ::testing::Test {
 protected:
  void SetUp() override {
    ASSERT_OK_AND_ASSIGN(tmp_, MakeTempDir("vault_test"));
  }
  void TearDown() override { RemoveAll(tmp_).IgnoreError(); }

  // A small collected dataset of toy/d (N=3, A=3, time limit 4, so some
  // episodes truncate), 3 rollouts.
  std::string Collect() {
    CollectConfig c;
    c.task = "toy/d";
    c.rollouts = 3;
    c.episodes_per_rollout = 5;
    c.seed = 7;
    c.reference_episodes = 4;
    c.out_dir = tmp_ + "/ds";
    c.show_progress = false;
    c.resolve_task = testing::ToyResolver();
    auto s = CollectDataset(c);
    EXPECT_TRUE(s.ok()) << s.status();
    return c.out_dir;
  }

  ImportVaultConfig Import(const std::string& vault, const std::string& task,
                           const std::string& out) {
    ImportVaultConfig c;
    c.vault_dir = vault;
    c.env = "toy";
    c.task = task;
    c.out_dir = tmp_ + "/" + out;
    c.reference_episodes = 0;
    c.resolve_task = testing::ToyResolver();
    return c;
  }

  void ExpectNothingWritten(const ImportVaultConfig& c) {
    EXPECT_FALSE(fs::exists(c.out_dir)) << c.out_dir;
    EXPECT_FALSE(fs::exists(c.out_dir + ".partial")) << c.out_dir;
  }

  std::string tmp_;
};

std::vector<uint8_t> AllRows(const DatasetReader& r, Field f) {
  const ArrayMeta& m = r.array(f).meta();
  std::vector<uint8_t> out(static_cast<size_t>(m.rows() * m.row_bytes()));
  EXPECT_OK(r.array(f).ReadRows(0, m.rows(), out.data()));
  return out;
}

struct RoundTripCase {
  bool zstd_nodes;
  bool numbered;
  size_t leaf_entries;
};

class RoundTripTest : public VaultTest,
                      public ::testing::WithParamInterface<RoundTripCase> {};

TEST_P(RoundTripTest, ImportOfExportEqualsTheDataset) {
  const std::string ds = Collect();
  ExportVaultConfig e;
  e.dataset_dir = ds;
  e.out_dir = tmp_ + "/vaults/toy/d.vlt/Mixed";
  e.zstd_nodes = GetParam().zstd_nodes;
  e.numbered_manifest = GetParam().numbered;
  e.max_leaf_entries = GetParam().leaf_entries;
  ASSERT_OK(ExportVault(e));
  EXPECT_FALSE(fs::exists(e.out_dir + ".partial"));
  ASSERT_TRUE(fs::exists(e.out_dir + "/metadata.json"));

  // The layout flashbax reads: version 1.2, OCDBT manifest, leaves.
  ASSERT_OK_AND_ASSIGN(auto db, OcdbtReader::Open(e.out_dir));
  EXPECT_EQ(db->manifest_file(), GetParam().numbered
                                     ? "manifest.0000000000000001"
                                     : "manifest.ocdbt");
  EXPECT_EQ(db->manifest().config.compression, GetParam().zstd_nodes ? 1u : 0u);
  EXPECT_EQ(db->manifest().versions.back().root_height,
            GetParam().leaf_entries < 10 ? 1 : 0);
  EXPECT_TRUE(db->entries().count("observations./.zarray"));
  EXPECT_TRUE(db->entries().count("observations./0.0.0.0"));
  EXPECT_TRUE(db->entries().count("infos.legals./0.0.0.0"));
  EXPECT_TRUE(db->entries().count("vault_index/0"));
  ASSERT_OK_AND_ASSIGN(std::string meta_text,
                       ReadFile(e.out_dir + "/metadata.json"));
  const nlohmann::json meta = nlohmann::json::parse(meta_text);
  EXPECT_EQ(meta["version"], 1.2);
  EXPECT_EQ(meta["structure_dtype"]["infos"]["legals"], "float32");
  ASSERT_OK_AND_ASSIGN(std::string zarray, db->Get("actions./.zarray"));
  ASSERT_OK_AND_ASSIGN(ZarrArray actions, ZarrArray::Parse(zarray, "a"));
  EXPECT_EQ(actions.shape[1], kTimeAxisMaxLength);
  EXPECT_EQ(actions.compressor.id, ZarrCompressor::Id::kGzip);

  if (GetParam().numbered) {
    // An older generation's manifest must be ignored: the newest one rules.
    ASSERT_OK(WriteFileAtomic(e.out_dir + "/manifest.0000000000000000", "old"));
  }
  ImportVaultConfig c = Import(e.out_dir, "d", "imported");
  ASSERT_OK_AND_ASSIGN(ImportSummary s, ImportVault(c));
  EXPECT_EQ(s.dropped_rows, 0);
  EXPECT_EQ(s.manifest_sha256.size(), 64u);
  ASSERT_OK_AND_ASSIGN(auto a, DatasetReader::Open(ds));
  ASSERT_OK_AND_ASSIGN(auto b, DatasetReader::Open(c.out_dir));
  ASSERT_OK(b->VerifyAll());
  nlohmann::json ja = a->manifest().ToJson(), jb = b->manifest().ToJson();
  ja.erase("collection");
  jb.erase("collection");
  EXPECT_EQ(ja, jb);  // includes every chunk's and metadata file's sha256
  for (int f = 0; f < kNumFields; ++f) {
    EXPECT_EQ(AllRows(*a, static_cast<Field>(f)),
              AllRows(*b, static_cast<Field>(f)))
        << FieldName(static_cast<Field>(f));
  }
  ASSERT_OK_AND_ASSIGN(DatasetStats sa, ComputeStats(ds));
  ASSERT_OK_AND_ASSIGN(DatasetStats sb, ComputeStats(c.out_dir));
  EXPECT_EQ(sa.all.episodes, sb.all.episodes);
  EXPECT_EQ(sa.all.mean, sb.all.mean);
}

INSTANTIATE_TEST_SUITE_P(Layouts, RoundTripTest,
                         ::testing::Values(RoundTripCase{true, false, 4096},
                                           RoundTripCase{false, true, 3}),
                         [](const auto& info) {
                           return std::string(info.param.zstd_nodes
                                                  ? "ZstdSingle"
                                                  : "RawNumberedTwoLevel");
                         });

// ------------------------------------------------------------ OG-MARL style

struct OgCase {
  double version;
  ZarrCompressor::Id codec;
  int64_t agent_chunk;  // chunking of the agent axis (N = whole)
  bool actions_trailing_one;
};

// Writes an OG-MARL-style vault for toy/a (N = 2, A = 3): B = 2 batch rows
// of T = 10 steps, each episodes of 3 (terminal) and 4 (truncated) steps
// then 3 steps of an unfinished episode; time chunks of 4 rows.
void WriteOgVault(const std::string& dir, const OgCase& c, int O) {
  const int64_t B = 2, T = 10, N = 2, A = 3;
  OcdbtWriter::Options wo;
  wo.max_leaf_entries = 5;
  auto w = OcdbtWriter::Create(dir, wo);
  ASSERT_TRUE(w.ok()) << w.status();
  nlohmann::json shapes, dtypes;
  auto leaf =
      [&](const std::string& name, std::vector<int64_t> rest, const char* dtype,
          const std::function<double(int64_t, int64_t, int64_t)>& value) {
        ZarrArray a;
        a.shape = {B, kTimeAxisMaxLength};
        a.shape.insert(a.shape.end(), rest.begin(), rest.end());
        a.chunks = {1, 4};
        a.chunks.insert(a.chunks.end(), rest.begin(), rest.end());
        if (a.chunks.size() > 2 && c.agent_chunk > 0)
          a.chunks[2] = c.agent_chunk;
        a.dtype = dtype;
        a.kind = dtype[1];
        a.item_size = 4;
        a.compressor.id = c.codec;
        ASSERT_OK((*w)->Put(name + "/.zarray", a.ToJson().dump()));
        const int64_t inner = rest.empty() ? 1 : rest[0];
        const int64_t tail = rest.size() > 1 ? rest[1] : 1;
        for (int64_t b = 0; b < B; ++b) {
          for (int64_t tc = 0; tc * 4 < T; ++tc) {
            const int64_t inner_chunks = a.shape.size() > 2 ? a.grid(2) : 1;
            for (int64_t ic = 0; ic < inner_chunks; ++ic) {
              std::string raw(static_cast<size_t>(a.chunk_bytes()), '\0');
              const int64_t ci = a.shape.size() > 2 ? a.chunks[2] : 1;
              for (int64_t t = 0; t < 4; ++t) {
                for (int64_t i = 0; i < ci; ++i) {
                  for (int64_t k = 0; k < tail; ++k) {
                    const int64_t gt = tc * 4 + t, gi = ic * ci + i;
                    if (gt >= T || gi >= inner) continue;
                    const double v = value(b * 100 + gt, gi, k);
                    const size_t at =
                        static_cast<size_t>((t * ci + i) * tail + k) * 4;
                    if (a.kind == 'f') {
                      const float f = static_cast<float>(v);
                      std::memcpy(raw.data() + at, &f, 4);
                    } else {
                      const int32_t x = static_cast<int32_t>(v);
                      std::memcpy(raw.data() + at, &x, 4);
                    }
                  }
                }
              }
              std::vector<int64_t> index(a.shape.size(), 0);
              index[0] = b;
              index[1] = tc;
              if (a.shape.size() > 2) index[2] = ic;
              auto enc = EncodeZarrChunk(a, raw);
              ASSERT_TRUE(enc.ok());
              ASSERT_OK((*w)->Put(name + "/" + a.ChunkKey(index), *enc));
            }
          }
        }
        std::vector<int64_t> s = {B, 500};
        s.insert(s.end(), rest.begin(), rest.end());
        std::string text = "(";
        for (size_t d = 0; d < s.size(); ++d)
          text += (d ? ", " : "") + std::to_string(s[d]);
        text += ")";
        const size_t dot = name.find('.');
        if (dot + 1 < name.size()) {
          shapes["infos"][name.substr(dot + 1, name.size() - dot - 2)] = text;
          dtypes["infos"][name.substr(dot + 1, name.size() - dot - 2)] =
              "float32";
        } else {
          shapes[name.substr(0, dot)] = text;
          dtypes[name.substr(0, dot)] = dtype[1] == 'f' ? "float32" : "int32";
        }
      };
  // Episode of step t (0..9): [0,3) ends terminal, [3,7) truncated, [7,10)
  // unfinished.
  auto step = [](int64_t bt) { return bt % 100; };
  leaf("observations.", {N, O}, "<f4", [](int64_t bt, int64_t i, int64_t k) {
    return static_cast<double>(bt * 10 + i) + 0.01 * static_cast<double>(k);
  });
  if (c.actions_trailing_one) {
    leaf("actions.", {N, 1}, "<i4",
         [&](int64_t bt, int64_t i, int64_t) { return (step(bt) + i) % A; });
  } else {
    leaf("actions.", {N}, "<i4",
         [&](int64_t bt, int64_t i, int64_t) { return (step(bt) + i) % A; });
  }
  leaf("rewards.", {N}, "<f4",
       [&](int64_t bt, int64_t, int64_t) { return 0.5 * step(bt); });
  leaf("terminals.", {N}, "<f4",
       [&](int64_t bt, int64_t, int64_t) { return step(bt) == 2 ? 1.0 : 0.0; });
  leaf("truncations.", {N}, "<f4",
       [&](int64_t bt, int64_t, int64_t) { return step(bt) == 6 ? 1.0 : 0.0; });
  leaf("infos.legals.", {N, A}, "<f4", [&](int64_t bt, int64_t i, int64_t k) {
    return k == (step(bt) + i + 1) % A ? 0.0 : 1.0;
  });
  leaf("infos.state.", {5}, "<f4",
       [](int64_t, int64_t, int64_t) { return 1.0; });

  ZarrArray index;
  index.shape = {1};
  index.chunks = {1};
  index.dtype = "<i4";
  index.kind = 'i';
  index.compressor.id = ZarrCompressor::Id::kBlosc;
  ASSERT_OK((*w)->Put("vault_index/.zarray", index.ToJson().dump()));
  const int32_t length = static_cast<int32_t>(T);
  auto enc = EncodeZarrChunk(
      index, absl::string_view(reinterpret_cast<const char*>(&length), 4));
  ASSERT_TRUE(enc.ok());
  ASSERT_OK((*w)->Put("vault_index/0", *enc));
  ASSERT_OK((*w)->Finish());
  nlohmann::json meta = {{"version", c.version},
                         {"structure_shape", shapes},
                         {"structure_dtype", dtypes}};
  if (c.version == 1.1) meta["compression"] = {{"id", "gzip"}, {"level", 5}};
  ASSERT_OK(WriteFileAtomic(dir + "/metadata.json", meta.dump()));
}

class OgMarlTest : public VaultTest,
                   public ::testing::WithParamInterface<OgCase> {};

TEST_P(OgMarlTest, ImportsCompleteEpisodesWithMappedFields) {
  const envs::Task& task = testing::ToyTasks().at("toy/a");
  const int O = task.spec.obs_dim;
  const std::string vault = tmp_ + "/og/Good";
  WriteOgVault(vault, GetParam(), O);
  ImportVaultConfig c = Import(vault, "a", "og_ds");
  ASSERT_OK_AND_ASSIGN(ImportSummary s, ImportVault(c));
  EXPECT_EQ(s.vault_rows, 20);
  EXPECT_EQ(s.dropped_rows, 6);  // 3 unfinished steps per batch row
  EXPECT_EQ(s.vault_version, GetParam().version);
  const DatasetManifest& m = s.manifest;
  EXPECT_EQ(m.timesteps, 14);
  EXPECT_EQ(m.episodes, 4);
  EXPECT_EQ(m.rollouts, 1);
  ASSERT_OK_AND_ASSIGN(auto r, DatasetReader::Open(c.out_dir));
  ASSERT_OK(r->VerifyAll());
  std::vector<float> obs(14 * 2 * O), team(14), rew(14 * 2);
  std::vector<int32_t> act(14 * 2);
  std::vector<uint8_t> legal(14 * 2 * 3), te(14), tr(14);
  ASSERT_OK(r->array(kObservations).ReadRows(0, 14, obs.data()));
  ASSERT_OK(r->array(kActions).ReadRows(0, 14, act.data()));
  ASSERT_OK(r->array(kLegal).ReadRows(0, 14, legal.data()));
  ASSERT_OK(r->array(kTeamRewards).ReadRows(0, 14, team.data()));
  ASSERT_OK(r->array(kRewards).ReadRows(0, 14, rew.data()));
  ASSERT_OK(r->array(kTerminated).ReadRows(0, 14, te.data()));
  ASSERT_OK(r->array(kTruncated).ReadRows(0, 14, tr.data()));
  for (int row = 0; row < 14; ++row) {
    const int b = row / 7, t = row % 7;
    const int bt = b * 100 + t;
    for (int i = 0; i < 2; ++i) {
      EXPECT_FLOAT_EQ(obs[(row * 2 + i) * O + 1], bt * 10 + i + 0.01f) << row;
      EXPECT_EQ(act[row * 2 + i], (t + i) % 3) << row;
      EXPECT_FLOAT_EQ(rew[row * 2 + i], 0.5f * t);
      for (int k = 0; k < 3; ++k)
        EXPECT_EQ(legal[(row * 2 + i) * 3 + k], k == (t + i + 1) % 3 ? 0 : 1);
    }
    EXPECT_FLOAT_EQ(team[row], 0.5f * t);  // the replicated team reward
    EXPECT_EQ(te[row], t == 2 ? 1 : 0) << row;
    EXPECT_EQ(tr[row], t == 6 ? 1 : 0) << row;
  }
  ASSERT_OK_AND_ASSIGN(DatasetStats st, ComputeStats(c.out_dir));
  EXPECT_EQ(st.all.episodes, 4);
  EXPECT_EQ(st.all.truncated, 2);
  EXPECT_DOUBLE_EQ(st.all.max, 0.5 * (3 + 4 + 5 + 6));
}

INSTANTIATE_TEST_SUITE_P(
    Versions, OgMarlTest,
    ::testing::Values(OgCase{0.1, ZarrCompressor::Id::kBlosc, 0, false},
                      OgCase{1.0, ZarrCompressor::Id::kBlosc, 1, true},
                      OgCase{1.1, ZarrCompressor::Id::kGzip, 0, false},
                      OgCase{1.2, ZarrCompressor::Id::kGzip, 1, false}),
    [](const auto& info) {
      const double v = info.param.version;
      return v == 0.1 ? "v0_1" : v == 1.0 ? "v1_0" : v == 1.1 ? "v1_1" : "v1_2";
    });

TEST_F(VaultTest, ShapeMismatchIsRefusedWithBothShapes) {
  const int O = testing::ToyTasks().at("toy/a").spec.obs_dim;
  const int Ob = testing::ToyTasks().at("toy/b").spec.obs_dim;
  const std::string vault = tmp_ + "/og/Good";
  WriteOgVault(vault, OgCase{1.2, ZarrCompressor::Id::kGzip, 0, false}, O);
  ImportVaultConfig c = Import(vault, "b", "wrong");  // N = 3, A = 4
  EXPECT_THAT(
      ImportVault(c).status(),
      StatusIs(absl::StatusCode::kInvalidArgument,
               AllOf(HasSubstr("observations."),
                     HasSubstr("(2, 10, 2, " + std::to_string(O) + ")"),
                     HasSubstr("(2, 10, 3, " + std::to_string(Ob) + ")"))));
  ExpectNothingWritten(c);
  c.env = "other";
  EXPECT_THAT(ImportVault(c).status(),
              StatusIs(absl::StatusCode::kNotFound));  // no task other/b
}

// ------------------------------------------------------------ bad input

// Copies the vault at `src` to `dst` through the writer, letting `edit`
// change or drop (return false) values.
void Rewrite(
    const std::string& src, const std::string& dst,
    const std::function<bool(const std::string&, std::string*)>& edit) {
  auto in = OcdbtReader::Open(src);
  ASSERT_TRUE(in.ok()) << in.status();
  auto out = OcdbtWriter::Create(dst, {});
  ASSERT_TRUE(out.ok());
  for (const auto& [key, ref] : (*in)->entries()) {
    auto v = (*in)->Read(ref, key);
    ASSERT_TRUE(v.ok());
    if (edit(key, &*v)) ASSERT_OK((*out)->Put(key, *v));
  }
  ASSERT_OK((*out)->Finish());
  fs::copy_file(src + "/metadata.json", dst + "/metadata.json");
}

std::string DataFileHolding(const std::string& vault, const std::string& key) {
  auto db = OcdbtReader::Open(vault);
  EXPECT_TRUE(db.ok());
  return vault + "/" + (*db)->entries().at(key).location.file.path();
}

TEST_F(VaultTest, DamagedVaultsAreDataLossNamingTheKeyAndWriteNothing) {
  const std::string ds = Collect();
  ExportVaultConfig e;
  e.dataset_dir = ds;
  e.out_dir = tmp_ + "/good";
  ASSERT_OK(ExportVault(e));
  int n = 0;
  auto expect_loss = [&](const std::string& vault,
                         const std::vector<std::string>& words) {
    ImportVaultConfig c = Import(vault, "d", "bad" + std::to_string(n++));
    absl::Status st = ImportVault(c).status();
    EXPECT_THAT(st, StatusIs(absl::StatusCode::kDataLoss)) << vault;
    for (const std::string& w : words)
      EXPECT_THAT(std::string(st.message()), HasSubstr(w)) << vault;
    ExpectNothingWritten(c);
  };

  // Truncated data file: the value file loses its last bytes.
  const std::string cut = tmp_ + "/cut";
  fs::copy(e.out_dir, cut, fs::copy_options::recursive);
  const std::string values = DataFileHolding(cut, "observations./0.0.0.0");
  fs::resize_file(values, fs::file_size(values) - 10);
  expect_loss(cut, {"key '", "truncated"});
  // Truncated manifest.
  const std::string cutm = tmp_ + "/cutm";
  fs::copy(e.out_dir, cutm, fs::copy_options::recursive);
  fs::resize_file(cutm + "/manifest.ocdbt", 30);
  expect_loss(cutm, {"manifest.ocdbt"});
  // Wrong CRC: one flipped byte in the b-tree node file.
  const std::string crc = tmp_ + "/crc";
  fs::copy(e.out_dir, crc, fs::copy_options::recursive);
  {
    auto db = OcdbtReader::Open(crc);
    ASSERT_TRUE(db.ok());
    const Location root = (*db)->manifest().versions.back().root;
    std::fstream f(crc + "/" + root.file.path(),
                   std::ios::in | std::ios::out | std::ios::binary);
    f.seekp(static_cast<std::streamoff>(root.offset + root.length / 2));
    f.put('\x5a');
  }
  expect_loss(crc, {"CRC-32C", "b-tree node"});
  // Missing chunk.
  const std::string missing = tmp_ + "/missing";
  Rewrite(e.out_dir, missing, [](const std::string& key, std::string*) {
    return key != "rewards./0.0.0";
  });
  expect_loss(missing, {"rewards./0.0.0", "missing"});
  ImportVaultConfig allow = Import(missing, "d", "allowed");
  allow.allow_missing_chunks = true;
  EXPECT_OK(ImportVault(allow).status());
  // Corrupt chunk: same length, garbage bytes.
  const std::string corrupt = tmp_ + "/corrupt";
  Rewrite(e.out_dir, corrupt, [](const std::string& key, std::string* v) {
    if (key == "infos.legals./0.0.0.0") {
      for (size_t i = 10; i < v->size(); ++i)
        (*v)[i] = static_cast<char>(i * 7);
    }
    return true;
  });
  expect_loss(corrupt, {"infos.legals./0.0.0.0", "gzip"});
  // Missing data file.
  const std::string gone = tmp_ + "/gone";
  fs::copy(e.out_dir, gone, fs::copy_options::recursive);
  fs::remove(DataFileHolding(gone, "actions./0.0.0"));
  expect_loss(gone, {"key '", "missing"});
}

// The zarr layer of an export, checked by python3-zarr / numcodecs (an
// independent zarr v2 implementation): every OCDBT key is dumped into a
// zarr directory store and read back by Python.
TEST_F(VaultTest, PythonZarrReadsTheExportedLeaves) {
  if (std::system(
          "/usr/bin/python3 -c 'import zarr, numcodecs' >/dev/null 2>&1") !=
      0) {
    GTEST_SKIP()
        << "/usr/bin/python3 with zarr not found (apt install python3-zarr)";
  }
  const std::string ds = Collect();
  ExportVaultConfig e;
  e.dataset_dir = ds;
  e.out_dir = tmp_ + "/v";
  ASSERT_OK(ExportVault(e));
  ASSERT_OK_AND_ASSIGN(auto db, OcdbtReader::Open(e.out_dir));
  const std::string store = tmp_ + "/store";
  for (const auto& [key, ref] : db->entries()) {
    ASSERT_OK_AND_ASSIGN(std::string v, db->Read(ref, key));
    const std::string path = store + "/" + key;
    ASSERT_OK(MakeDirs(fs::path(path).parent_path().string()));
    ASSERT_OK(WriteFileAtomic(path, v));
  }
  ASSERT_OK(WriteFileAtomic(tmp_ + "/read.py", R"PY(
import hashlib, sys
import zarr
s = sys.argv[1]
n = int(zarr.open_array(s + "/vault_index", mode="r")[0])
print(n)
for leaf in ["observations.", "actions.", "infos.team_rewards."]:
    a = zarr.open_array(s + "/" + leaf, mode="r")
    print(hashlib.sha256(a[0, :n].tobytes()).hexdigest())
)PY"));
  FILE* p =
      ::popen(("/usr/bin/python3 " + tmp_ + "/read.py " + store).c_str(), "r");
  ASSERT_NE(p, nullptr);
  std::string out;
  char buf[4096];
  size_t got;
  while ((got = std::fread(buf, 1, sizeof(buf), p)) > 0) out.append(buf, got);
  ASSERT_EQ(::pclose(p), 0) << out;
  ASSERT_OK_AND_ASSIGN(auto r, DatasetReader::Open(ds));
  std::string expected = std::to_string(r->rows()) + "\n";
  for (Field f : {kObservations, kActions, kTeamRewards}) {
    const std::vector<uint8_t> rows = AllRows(*r, f);
    expected += Sha256Hex(rows.data(), rows.size()) + "\n";
  }
  EXPECT_EQ(out, expected);
}

TEST_F(VaultTest, ExportRefusesAnExistingTarget) {
  const std::string ds = Collect();
  ExportVaultConfig e;
  e.dataset_dir = ds;
  e.out_dir = tmp_ + "/v";
  ASSERT_OK(ExportVault(e));
  EXPECT_THAT(ExportVault(e), StatusIs(absl::StatusCode::kAlreadyExists));
}

}  // namespace
}  // namespace mtmarl::data::vault
