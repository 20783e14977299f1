// Tests of the Zarr v2 storage layer and the dataset directory format.
#include <sys/stat.h>
#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "common/file_util.h"
#include "common/logging.h"
#include "common/rng.h"
#include "common/status_macros.h"
#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "worker/data/dataset.h"
#include "worker/data/zarr.h"

namespace mtmarl::data {
namespace {

using ::mtmarl::testing::IsOk;
using ::mtmarl::testing::StatusIs;
using ::testing::HasSubstr;

class TempDir {
 public:
  TempDir() {
    auto d = MakeTempDir("mtdata_store_test");
    MT_CHECK(d.ok());
    path_ = *d;
  }
  ~TempDir() { (void)RemoveAll(path_); }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

ArrayMeta FloatMeta(Compressor c, int64_t inner, int64_t chunk_rows) {
  ArrayMeta m;
  m.shape = {0, inner};
  m.chunks = {chunk_rows, inner};
  m.dtype = DType::kFloat32;
  m.compressor = c;
  return m;
}

std::vector<float> Ramp(int64_t n, float scale) {
  std::vector<float> v(n);
  for (int64_t i = 0; i < n; ++i) v[i] = scale * static_cast<float>(i) - 3.5f;
  return v;
}

void CorruptByte(const std::string& path) {
  std::fstream f(path, std::ios::in | std::ios::out | std::ios::binary);
  ASSERT_TRUE(f.good()) << path;
  f.seekg(7);
  char c;
  f.read(&c, 1);
  c ^= 0x5a;
  f.seekp(7);
  f.write(&c, 1);
}

void Truncate(const std::string& path, off_t size) {
  ASSERT_EQ(::truncate(path.c_str(), size), 0);
}

class ArrayRoundTrip : public ::testing::TestWithParam<Compressor> {};

TEST_P(ArrayRoundTrip, RowsAcrossChunksReadBackExactly) {
  TempDir tmp;
  const int64_t inner = 3, rows = 100;
  ASSERT_OK_AND_ASSIGN(
      auto w,
      ArrayWriter::Create(tmp.path() + "/a", FloatMeta(GetParam(), inner, 16)));
  const std::vector<float> data = Ramp(rows * inner, 0.25f);
  // Uneven appends crossing chunk boundaries.
  int64_t done = 0;
  for (int64_t n : {1, 15, 17, 40, 27}) {
    ASSERT_OK(w->Append(data.data() + done * inner, n));
    done += n;
  }
  ASSERT_EQ(done, rows);
  ASSERT_OK(w->Finish({{"x", 1}}));
  std::map<int64_t, std::string> hashes = w->chunk_hashes();
  ASSERT_EQ(hashes.size(), 7u);  // ceil(100 / 16)

  ASSERT_OK_AND_ASSIGN(auto r, ArrayReader::Open(tmp.path() + "/a", hashes));
  EXPECT_EQ(r->meta().rows(), rows);
  EXPECT_EQ(r->meta().compressor, GetParam());
  std::vector<float> back(rows * inner, -1.f);
  ASSERT_OK(r->ReadRows(0, rows, back.data()));
  EXPECT_EQ(back, data);
  // A window straddling a chunk boundary.
  std::vector<float> window(20 * inner);
  ASSERT_OK(r->ReadRows(10, 20, window.data()));
  EXPECT_TRUE(
      std::equal(window.begin(), window.end(), data.begin() + 10 * inner));
  // The edge chunk is zero-padded to the full chunk shape.
  std::vector<uint8_t> last;
  ASSERT_OK(r->ReadChunk(6, &last));
  ASSERT_EQ(last.size(), 16u * inner * 4);
  const float* lf = reinterpret_cast<const float*>(last.data());
  // Rows 96..99 are the chunk's first 4 rows; row 100 on is padding.
  EXPECT_EQ(lf[4 * inner - 1], data[rows * inner - 1]);
  for (int64_t i = 4 * inner; i < 16 * inner; ++i) EXPECT_EQ(lf[i], 0.f);
}

TEST_P(ArrayRoundTrip, RestoreContinuesIdentically) {
  TempDir tmp;
  const int64_t inner = 2;
  const std::vector<float> data = Ramp(90 * inner, 1.5f);
  // Reference: one uninterrupted writer.
  ASSERT_OK_AND_ASSIGN(auto ref,
                       ArrayWriter::Create(tmp.path() + "/ref",
                                           FloatMeta(GetParam(), inner, 16)));
  ASSERT_OK(ref->Append(data.data(), 90));
  ASSERT_OK(ref->Finish({}));
  // Interrupted: 37 rows, flush, then a fresh writer restores and appends the
  // rest.
  std::map<int64_t, std::string> committed;
  {
    ASSERT_OK_AND_ASSIGN(auto w,
                         ArrayWriter::Create(tmp.path() + "/b",
                                             FloatMeta(GetParam(), inner, 16)));
    ASSERT_OK(w->Append(data.data(), 37));
    ASSERT_OK(w->Flush());
    for (auto& [k, v] : w->chunk_hashes()) {
      if (k < 2) committed[k] = v;
    }
    // Rows appended after the commit but "lost" in the crash.
    ASSERT_OK(w->Append(data.data() + 37 * inner, 5));
    ASSERT_OK(w->Flush());
  }
  ASSERT_OK_AND_ASSIGN(
      auto w2,
      ArrayWriter::Create(tmp.path() + "/b", FloatMeta(GetParam(), inner, 16)));
  ASSERT_OK(w2->Restore(37, committed));
  ASSERT_OK(w2->Append(data.data() + 37 * inner, 53));
  ASSERT_OK(w2->Finish({}));
  EXPECT_EQ(w2->chunk_hashes(), ref->chunk_hashes());
}

INSTANTIATE_TEST_SUITE_P(Compressors, ArrayRoundTrip,
                         ::testing::Values(Compressor::kNone,
                                           Compressor::kZstd),
                         [](const auto& info) {
                           return std::string(CompressorName(info.param));
                         });

TEST(ArrayReaderTest, CorruptedAndTruncatedChunksAreDataLossNamingTheFile) {
  for (Compressor c : {Compressor::kZstd, Compressor::kNone}) {
    TempDir tmp;
    ASSERT_OK_AND_ASSIGN(
        auto w, ArrayWriter::Create(tmp.path() + "/a", FloatMeta(c, 4, 32)));
    const std::vector<float> data = Ramp(100 * 4, 0.5f);
    ASSERT_OK(w->Append(data.data(), 100));
    ASSERT_OK(w->Finish({}));
    const std::string chunk1 = tmp.path() + "/a/1.0";
    const std::string chunk2 = tmp.path() + "/a/2.0";
    CorruptByte(chunk1);
    Truncate(chunk2, 10);
    ASSERT_OK_AND_ASSIGN(
        auto r, ArrayReader::Open(tmp.path() + "/a", w->chunk_hashes()));
    std::vector<uint8_t> buf;
    EXPECT_OK(r->ReadChunk(0, &buf));
    EXPECT_THAT(r->ReadChunk(1, &buf),
                StatusIs(absl::StatusCode::kDataLoss, HasSubstr(chunk1)));
    EXPECT_THAT(r->ReadChunk(2, &buf),
                StatusIs(absl::StatusCode::kDataLoss, HasSubstr(chunk2)));
    ASSERT_EQ(std::remove((tmp.path() + "/a/3.0").c_str()), 0);
    EXPECT_THAT(r->ReadChunk(3, &buf),
                StatusIs(absl::StatusCode::kDataLoss, HasSubstr("3.0")));
    if (c == Compressor::kNone) {
      EXPECT_OK(r->MapChunk(0).status());
      EXPECT_THAT(r->MapChunk(1).status(),
                  StatusIs(absl::StatusCode::kDataLoss, HasSubstr(chunk1)));
      EXPECT_THAT(r->MapChunk(2).status(),
                  StatusIs(absl::StatusCode::kDataLoss, HasSubstr(chunk2)));
    }
  }
}

TEST(ArrayMetaTest, RejectsUnsupportedZarray) {
  nlohmann::json z = FloatMeta(Compressor::kZstd, 3, 16).ToZarrJson();
  EXPECT_OK(ArrayMeta::FromZarrJson(z, "x").status());
  nlohmann::json bad = z;
  bad["compressor"] = {{"id", "blosc"}};
  EXPECT_THAT(
      ArrayMeta::FromZarrJson(bad, "f/.zarray").status(),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("f/.zarray")));
  bad = z;
  bad["chunks"] = {16, 1};
  EXPECT_THAT(
      ArrayMeta::FromZarrJson(bad, "x").status(),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("first axis")));
  bad = z;
  bad["dtype"] = "<f8";
  EXPECT_THAT(ArrayMeta::FromZarrJson(bad, "x").status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("<f8")));
}

TEST(ChunkRowsTest, PowerOfTwoNotAboveTarget) {
  EXPECT_EQ(ChooseChunkRows(4, 1 << 19), 1 << 17);
  EXPECT_EQ(ChooseChunkRows(100, 1 << 19),
            4096);  // 4096*100 = 409600 <= 524288 < 819200
  EXPECT_EQ(ChooseChunkRows(1 << 20, 1 << 19), 16);
}

// A synthetic dataset with every field, to test the directory format.
struct Synthetic {
  static constexpr int kN = 3, kO = 5, kA = 4;
  std::vector<int64_t> rollout_rows = {37, 50, 13};
  int64_t rows = 100;
  std::vector<float> obs, rewards, team;
  std::vector<int32_t> actions, rollout;
  std::vector<uint8_t> legal, term, trunc;

  Synthetic() {
    Rng rng(7, 1);
    obs.resize(rows * kN * kO);
    for (float& x : obs) x = static_cast<float>(rng.UniformInt(-2, 9));
    actions.resize(rows * kN);
    for (int32_t& a : actions) a = static_cast<int32_t>(rng.Below(kA));
    legal.resize(rows * kN * kA);
    for (uint8_t& l : legal) l = rng.Bernoulli(0.7);
    rewards.resize(rows * kN);
    for (float& r : rewards) r = rng.UniformFloat(-1.f, 1.f);
    team.resize(rows);
    term.resize(rows);
    trunc.resize(rows);
    for (int64_t t = 0; t < rows; ++t) {
      team[t] = rewards[t * kN] + rewards[t * kN + 1] + rewards[t * kN + 2];
      term[t] = (t % 9 == 8);
      trunc[t] = (t % 13 == 12) && !term[t];
    }
    for (int r = 0; r < 3; ++r) {
      for (int64_t i = 0; i < rollout_rows[r]; ++i) rollout.push_back(r);
    }
  }

  DatasetManifest Manifest() const {
    DatasetManifest m;
    m.task = "test/synthetic";
    m.family = "test";
    m.num_agents = kN;
    m.obs_dim = kO;
    m.num_actions = kA;
    m.time_limit = 13;
    m.seed = 42;
    m.rollouts = 3;
    m.episodes_per_rollout = 4;
    m.episodes = 12;
    m.reference = {1.5, 0.25, 320, 9, "expert"};
    int64_t row = 0;
    for (int r = 0; r < 3; ++r) {
      CheckpointStats c;
      c.rollout = r;
      c.quality = r / 2.0;
      c.episodes = 4;
      c.timesteps = rollout_rows[r];
      c.first_row = row;
      row += c.timesteps;
      m.checkpoints.push_back(c);
    }
    return m;
  }

  absl::Status Write(const std::string& dir, Compressor c,
                     int64_t target) const {
    RETURN_IF_ERROR(MakeDirs(dir));
    DatasetWriter::Layout layout{kN, kO, kA, c, 3, target};
    ASSIGN_OR_RETURN(auto w, DatasetWriter::Create(dir, layout));
    for (int64_t start = 0; start < rows; start += 30) {
      const int64_t n = std::min<int64_t>(30, rows - start);
      RETURN_IF_ERROR(w->Append(
          n, obs.data() + start * kN * kO, actions.data() + start * kN,
          legal.data() + start * kN * kA, rewards.data() + start * kN,
          team.data() + start, term.data() + start, trunc.data() + start,
          rollout.data() + start));
    }
    DatasetManifest m = Manifest();
    return w->Finish(&m);
  }
};

TEST(DatasetTest, WriteReadRoundTripAndManifest) {
  TempDir tmp;
  Synthetic s;
  const std::string dir = tmp.path() + "/ds";
  ASSERT_OK(s.Write(dir, Compressor::kZstd, 256));
  ASSERT_OK_AND_ASSIGN(DatasetManifest m, ReadManifest(dir));
  EXPECT_EQ(m.task, "test/synthetic");
  EXPECT_EQ(m.timesteps, s.rows);
  EXPECT_EQ(m.reference.mean, 1.5);
  EXPECT_EQ(m.checkpoints.size(), 3u);
  EXPECT_EQ(m.checkpoints[2].first_row, 87);
  // Every chunk file is listed with its sha256.
  int64_t expected_chunks = 0;
  for (const auto& [name, meta] : m.arrays)
    expected_chunks += meta.num_chunks();
  EXPECT_EQ(static_cast<int64_t>(m.chunk_sha256.size()), expected_chunks);
  ASSERT_OK_AND_ASSIGN(std::string obs0, ReadFile(dir + "/observations/0.0.0"));
  EXPECT_EQ(m.chunk_sha256.at("observations/0.0.0"),
            Sha256Hex(obs0.data(), obs0.size()));

  ASSERT_OK_AND_ASSIGN(auto r, DatasetReader::Open(dir));
  ASSERT_OK(r->VerifyAll());
  std::vector<float> obs(s.obs.size());
  ASSERT_OK(r->array(kObservations).ReadRows(0, s.rows, obs.data()));
  EXPECT_EQ(obs, s.obs);
  std::vector<uint8_t> legal(s.legal.size());
  ASSERT_OK(r->array(kLegal).ReadRows(0, s.rows, legal.data()));
  EXPECT_EQ(legal, s.legal);
  std::vector<int32_t> rollout(s.rows);
  ASSERT_OK(r->array(kRollout).ReadRows(0, s.rows, rollout.data()));
  EXPECT_EQ(rollout, s.rollout);
  std::vector<uint8_t> trunc(s.rows);
  ASSERT_OK(r->array(kTruncated).ReadRows(0, s.rows, trunc.data()));
  EXPECT_EQ(trunc, s.trunc);
}

TEST(DatasetTest, CorruptChunkIsDetectedOnRead) {
  TempDir tmp;
  Synthetic s;
  const std::string dir = tmp.path() + "/ds";
  ASSERT_OK(s.Write(dir, Compressor::kZstd, 256));
  CorruptByte(dir + "/actions/1.0");
  ASSERT_OK_AND_ASSIGN(auto r, DatasetReader::Open(dir));
  EXPECT_THAT(r->VerifyAll(), StatusIs(absl::StatusCode::kDataLoss,
                                       HasSubstr(dir + "/actions/1.0")));
  std::vector<int32_t> actions(s.actions.size());
  EXPECT_THAT(r->array(kActions).ReadRows(0, s.rows, actions.data()),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("actions/1.0")));
}

TEST(DatasetTest, CorruptZarrMetadataIsDetectedByVerify) {
  TempDir tmp;
  Synthetic s;
  const std::string dir = tmp.path() + "/ds";
  ASSERT_OK(s.Write(dir, Compressor::kZstd, 256));
  ASSERT_OK_AND_ASSIGN(DatasetManifest m, ReadManifest(dir));
  // Root and per-array metadata are all listed.
  EXPECT_EQ(m.metadata_sha256.count(".zattrs"), 1u);
  EXPECT_EQ(m.metadata_sha256.count("observations/.zattrs"), 1u);
  EXPECT_EQ(m.metadata_sha256.count("actions/.zarray"), 1u);
  ASSERT_OK_AND_ASSIGN(auto good, DatasetReader::Open(dir));
  ASSERT_OK(good->VerifyAll());
  // .zattrs is not read by our reader, so only verify can see this.
  CorruptByte(dir + "/observations/.zattrs");
  ASSERT_OK_AND_ASSIGN(auto r, DatasetReader::Open(dir));
  EXPECT_THAT(r->VerifyAll(),
              StatusIs(absl::StatusCode::kDataLoss,
                       HasSubstr(dir + "/observations/.zattrs")));
}

TEST(DatasetTest, MissingAndForeignDirectoriesAreClearErrors) {
  TempDir tmp;
  EXPECT_THAT(
      ReadManifest(tmp.path() + "/nope").status(),
      StatusIs(absl::StatusCode::kNotFound, HasSubstr("does not exist")));
  EXPECT_THAT(
      ReadManifest(tmp.path()).status(),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("manifest.json")));
  ASSERT_OK(WriteFileAtomic(tmp.path() + "/manifest.json", R"({"hello": 1})"));
  EXPECT_THAT(ReadManifest(tmp.path()).status(),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("not an mtmarl dataset")));
  ASSERT_OK(WriteFileAtomic(tmp.path() + "/manifest.json", "{not json"));
  EXPECT_THAT(ReadManifest(tmp.path()).status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("JSON")));
}

TEST(DatasetTest, ArrayDisagreeingWithManifestIsRejected) {
  TempDir tmp;
  Synthetic s;
  const std::string dir = tmp.path() + "/ds";
  ASSERT_OK(s.Write(dir, Compressor::kNone, 256));
  ASSERT_OK_AND_ASSIGN(std::string z, ReadFile(dir + "/rewards/.zarray"));
  nlohmann::json j = nlohmann::json::parse(z);
  j["shape"][0] = 99;
  ASSERT_OK(WriteFileAtomic(dir + "/rewards/.zarray", j.dump()));
  EXPECT_THAT(
      DatasetReader::Open(dir).status(),
      StatusIs(absl::StatusCode::kDataLoss, HasSubstr("rewards/.zarray")));
}

// One parser for the checkpoint list (the manifest's and the collection
// resume state's): it round-trips and refuses a list that does not tile the
// rows rollout by rollout.
TEST(CheckpointListTest, RoundTripsAndRefusesListsThatDoNotTileTheRows) {
  std::vector<CheckpointStats> list(3);
  for (int r = 0; r < 3; ++r) {
    list[r].rollout = r;
    list[r].quality = r / 2.0;
    list[r].episodes = 2;
    list[r].timesteps = 10 + r;
    list[r].first_row = r == 0 ? 0 : list[r - 1].first_row + 10 + r - 1;
    list[r].return_mean = 0.25 * r;
  }
  const nlohmann::json j = CheckpointsToJson(list);
  ASSERT_OK_AND_ASSIGN(std::vector<CheckpointStats> back,
                       CheckpointsFromJson(j, 3, 33, "m"));
  ASSERT_EQ(back.size(), 3u);
  EXPECT_EQ(back[2].first_row, 21);
  EXPECT_EQ(back[1].quality, 0.5);
  EXPECT_EQ(back[2].return_mean, 0.5);
  // Fewer entries than rollouts (a prefix is only right when the count says
  // so), a gap in the rows, a row total that is not the dataset's.
  EXPECT_THAT(CheckpointsFromJson(j, 4, 33, "m").status(),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("m: 3 checkpoints listed for 4 rollouts")));
  ASSERT_OK(
      CheckpointsFromJson(
          nlohmann::json(std::vector<nlohmann::json>{j[0], j[1]}), 2, 21, "m")
          .status());
  nlohmann::json gap = j;
  gap[2]["first_row"] = 22;
  EXPECT_THAT(CheckpointsFromJson(gap, 3, 33, "m").status(),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("checkpoint 2 has inconsistent")));
  EXPECT_THAT(CheckpointsFromJson(j, 3, 34, "m").status(),
              StatusIs(absl::StatusCode::kInvalidArgument,
                       HasSubstr("cover 33 rows, the dataset has 34")));
  nlohmann::json typo = j;
  typo[0].erase("return_max");
  EXPECT_THAT(
      CheckpointsFromJson(typo, 3, 33, "m").status(),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("return_max")));
}

TEST(QualityFilterTest, SubsetsSplitAtTwoThirds) {
  int low = 0;
  for (int j = 0; j < 122; ++j)
    low += RolloutInSubset(j, 122, QualityFilter::kLow);
  EXPECT_EQ(low, 82);  // j < 81.33
  for (int j = 0; j < 122; ++j) {
    EXPECT_NE(RolloutInSubset(j, 122, QualityFilter::kLow),
              RolloutInSubset(j, 122, QualityFilter::kHigh));
    EXPECT_TRUE(RolloutInSubset(j, 122, QualityFilter::kAll));
  }
  EXPECT_TRUE(RolloutInSubset(1, 3, QualityFilter::kLow));
  EXPECT_TRUE(RolloutInSubset(2, 3, QualityFilter::kHigh));
  EXPECT_THAT(
      ParseQualityFilter("medium").status(),
      StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr("medium")));
}

// python3-zarr (an independent Zarr v2 implementation) must read the same
// values.
std::string FindPythonWithZarr() {
  for (const char* py : {"/usr/bin/python3", "python3"}) {
    const std::string cmd =
        absl::StrCat(py, " -c 'import zarr, numcodecs' >/dev/null 2>&1");
    if (std::system(cmd.c_str()) == 0) return py;
  }
  return "";
}

std::string RunCommand(const std::string& cmd, int* rc) {
  std::string out;
  FILE* p = ::popen(cmd.c_str(), "r");
  if (p == nullptr) {
    *rc = -1;
    return out;
  }
  char buf[4096];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof(buf), p)) > 0) out.append(buf, n);
  *rc = ::pclose(p);
  return out;
}

TEST(DatasetTest, PythonZarrReadsIdenticalValues) {
  const std::string py = FindPythonWithZarr();
  if (py.empty())
    GTEST_SKIP()
        << "python3 with zarr+numcodecs not found (apt install python3-zarr)";
  Synthetic s;
  for (Compressor c : {Compressor::kZstd, Compressor::kNone}) {
    TempDir tmp;
    const std::string dir = tmp.path() + "/ds";
    ASSERT_OK(s.Write(dir, c, 256));
    const std::string script = tmp.path() + "/read.py";
    ASSERT_OK(WriteFileAtomic(script, R"PY(
import hashlib, json, sys
import numpy as np, zarr
g = zarr.open_group(sys.argv[1], mode="r")
out = {}
for name in ["observations", "actions", "legal", "rewards", "team_rewards", "terminated",
             "truncated", "rollout"]:
    a = g[name][:]
    out[name] = {"shape": list(a.shape), "dtype": a.dtype.str,
                 "sha256": hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()}
out["_attrs_task"] = g.attrs["task"]
print(json.dumps(out))
)PY"));
    int rc = 0;
    const std::string out =
        RunCommand(absl::StrCat(py, " ", script, " ", dir), &rc);
    ASSERT_EQ(rc, 0) << out;
    nlohmann::json j = nlohmann::json::parse(out);
    auto expect = [&](const char* name, const void* data, size_t bytes,
                      std::vector<int64_t> shape, const char* dtype) {
      SCOPED_TRACE(name);
      EXPECT_EQ(j[name]["shape"].get<std::vector<int64_t>>(), shape);
      EXPECT_EQ(j[name]["dtype"], dtype);
      EXPECT_EQ(j[name]["sha256"], Sha256Hex(data, bytes));
    };
    const int64_t T = s.rows;
    expect("observations", s.obs.data(), s.obs.size() * 4, {T, s.kN, s.kO},
           "<f4");
    expect("actions", s.actions.data(), s.actions.size() * 4, {T, s.kN}, "<i4");
    expect("legal", s.legal.data(), s.legal.size(), {T, s.kN, s.kA}, "|b1");
    expect("rewards", s.rewards.data(), s.rewards.size() * 4, {T, s.kN}, "<f4");
    expect("team_rewards", s.team.data(), s.team.size() * 4, {T}, "<f4");
    expect("terminated", s.term.data(), s.term.size(), {T}, "|b1");
    expect("truncated", s.trunc.data(), s.trunc.size(), {T}, "|b1");
    expect("rollout", s.rollout.data(), s.rollout.size() * 4, {T}, "<i4");
    EXPECT_EQ(j["_attrs_task"], "test/synthetic");
  }
}

}  // namespace
}  // namespace mtmarl::data
