// R6 (docs/reliability.md): corrupted artifacts and dataset chunks (flipped
// bytes, truncation) are detected, reported as DATA_LOSS / a verify failure
// naming the artifact or chunk, and never handed on as good data.
// - A dataset collected by a real mtworker, corrupted in the coordinator's
//   blob store: `mtctl artifacts get` fails naming the digest and writes no
//   file; the worker-side client (rpc::DownloadBytes) gets DATA_LOSS.
// - A committed checkpoint (train job run by a simulated worker through the
//   real protocol), corrupted the same way: the eval job's input download
//   fails with DATA_LOSS naming the digest; once a good copy is uploaded
//   again (same digest) the download succeeds.
// - An upload whose bytes do not match its digest: DATA_LOSS, nothing stored.
// - Dataset chunks on disk (mtdata collect): a flipped byte or a truncated
//   chunk makes `mtdata verify` fail naming the chunk.
#include <dirent.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <fstream>
#include <functional>

#include "common/file_util.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "rpc/artifacts.h"
#include "rpc/client.h"
#include "tests/reliability/rel_fixture.h"
#include "tests/reliability/rel_util.h"

namespace mtmarl::rel {
namespace {

using json = nlohmann::json;
using ::testing::AnyOf;
using ::testing::HasSubstr;

std::string BlobPath(const std::string& coord_dir, const std::string& digest) {
  const std::string hex = digest.substr(digest.find(':') + 1);
  return coord_dir + "/blobs/" + hex.substr(0, 2) + "/" + hex;
}

void FlipByte(const std::string& path, size_t at) {
  std::string bytes = ReadFile(path).value_or("");
  ASSERT_GT(bytes.size(), at) << path;
  bytes[at] = static_cast<char>(bytes[at] ^ 0x5a);
  ::chmod(path.c_str(), 0644);
  std::ofstream(path, std::ios::binary | std::ios::trunc) << bytes;
}

void Truncate(const std::string& path) {
  std::string bytes = ReadFile(path).value_or("");
  ASSERT_GT(bytes.size(), 2u) << path;
  ::chmod(path.c_str(), 0644);
  ASSERT_EQ(::truncate(path.c_str(), bytes.size() / 2), 0);
}

bool Exists(const std::string& p) { return ::access(p.c_str(), F_OK) == 0; }

class CorruptTest : public CoordinatorTest {
 protected:
  void SetUp() override { ASSERT_NO_FATAL_FAILURE(MakeRoot("rel-r6")); }
  void TearDown() override {
    worker_.Signal(SIGKILL);
    CoordinatorTest::TearDown();
  }
  // The coordinator and a client of it.
  void StartCoordinator() {
    ASSERT_NO_FATAL_FAILURE(CoordinatorTest::StartCoordinator());
    rpc::Config cc;
    cc.address = addr_;
    auto c = rpc::Client::Create(cc);
    ASSERT_TRUE(c.ok());
    client_ = std::move(*c);
  }
  // `mtctl artifacts get` must fail naming the digest and leave no file.
  void ExpectGetFails(const std::string& id, const std::string& digest) {
    const std::string out = root_ + "/got";
    e2e::RunResult r =
        e2e::RunProgram({e2e::Bin("mtctl"), "--coordinator", addr_, "artifacts",
                         "get", id, "-o", out});
    EXPECT_EQ(r.exit_code, 1) << r.err;
    EXPECT_THAT(r.err, HasSubstr(digest.substr(digest.find(':') + 1, 16)))
        << r.err;
    EXPECT_FALSE(Exists(out)) << "a corrupted artifact was written to " << out;
    auto bytes = rpc::DownloadBytes(*client_, digest);
    EXPECT_EQ(bytes.status().code(), absl::StatusCode::kDataLoss)
        << bytes.status();
  }

  Child worker_;
  std::shared_ptr<rpc::Client> client_;
};

TEST_F(CorruptTest, CorruptedDatasetArtifactIsDetectedAndNamed) {
  StartCoordinator();
  const std::string file = root_ + "/sweep.yaml";
  std::ofstream(file) << "name: r6\nenv: lbf\nalgorithms: [bc]\nseeds: [0]\n"
                         "train_tasks: [8x8-2p-2f]\n"
                         "dataset: {rollouts: 4, quality: all}\n"
                         "collect: {episodes_per_rollout: 2}\n";
  e2e::RunResult raw;
  json sub = CtlAt(addr_, {"submit", file}, &raw);
  ASSERT_TRUE(sub.is_object()) << raw.err;
  ASSERT_TRUE(
      StartWorker(&worker_, addr_, "w0", root_ + "/cache", root_ + "/w0.log"));
  std::string collect;
  ASSERT_TRUE(e2e::WaitFor(
      [&] {
        json j = CtlAt(addr_, {"jobs", "--kind", "collect"});
        if (!j.is_array() || j.empty()) return false;
        collect = j[0]["job"];
        return j[0]["state"] == "SUCCEEDED";
      },
      90))
      << Tail(root_ + "/w0.log");
  worker_.Signal(SIGKILL);
  json d = CtlAt(addr_, {"job", collect});
  const std::string digest = d["outputs"][0]["digest"];
  const std::string blob = BlobPath(root_ + "/coord", digest);
  ASSERT_TRUE(Exists(blob)) << blob;
  const std::string good = ReadFile(blob).value_or("");
  // Intact: the download works.
  ASSERT_TRUE(rpc::DownloadBytes(*client_, digest).ok());
  // A flipped byte in the middle.
  FlipByte(blob, good.size() / 2);
  ExpectGetFails(digest, digest);
  // Truncated to half.
  std::ofstream(blob, std::ios::binary | std::ios::trunc) << good;
  Truncate(blob);
  ExpectGetFails(digest, digest);
  // The good copy back: fine again.
  std::ofstream(blob, std::ios::binary | std::ios::trunc) << good;
  auto again = rpc::DownloadBytes(*client_, digest);
  ASSERT_TRUE(again.ok()) << again.status();
  EXPECT_EQ(*again, good);
}

TEST_F(CorruptTest, CorruptedCheckpointFailsTheEvalInputWithDataLoss) {
  StartCoordinator();
  v1::SubmitRequest req;
  req.set_spec_yaml(
      "name: r6-ckpt\nenv: lbf\nalgorithms: [bc]\nseeds: [0]\n"
      "train_tasks: [8x8-2p-2f]\ntest_tasks: [12x12-4p-5f]\n"
      "dataset: {rollouts: 2, quality: all}\n"
      "eval: {episodes: 4, checkpoint: best, on: [test]}\n");
  auto sub = client_->Submit(req);
  ASSERT_TRUE(sub.ok()) << sub.status();
  v1::WorkerInfo info;
  info.set_worker_id("sim");
  info.add_queues("gpu");
  info.add_queues("cpu");
  std::string ckpt_digest, ckpt_bytes(64 << 10, '\0');
  for (size_t i = 0; i < ckpt_bytes.size(); ++i)
    ckpt_bytes[i] = static_cast<char>((i * 131) & 0xff);
  std::string train_job;
  // collect, then train (commits a checkpoint), then the eval lease.
  for (int step = 0; step < 3; ++step) {
    v1::SynchronizeRequest s;
    *s.mutable_worker() = info;
    auto r = client_->Synchronize(s);
    ASSERT_TRUE(r.ok()) << r.status();
    ASSERT_TRUE(r->has_assignment()) << "step " << step;
    const v1::Assignment& a = r->assignment();
    if (a.kind() == v1::EVAL) {
      // The eval job's input is the checkpoint.
      ASSERT_EQ(a.inputs_size(), 1);
      EXPECT_EQ(a.inputs(0).digest(), ckpt_digest);
      // Corrupt it on the coordinator's disk: the download is refused.
      const std::string blob = BlobPath(root_ + "/coord", ckpt_digest);
      ASSERT_TRUE(Exists(blob)) << blob;
      FlipByte(blob, 1000);
      ExpectGetFails("ckpt-" + train_job + "-10", ckpt_digest);
      Truncate(blob);
      ExpectGetFails(ckpt_digest, ckpt_digest);
      // A good copy uploaded again (same digest) repairs it.
      ::unlink(blob.c_str());
      auto up =
          rpc::UploadBytes(*client_, ckpt_bytes, "checkpoint", &a.lease());
      ASSERT_TRUE(up.ok()) << up.status();
      auto got = rpc::DownloadBytes(*client_, ckpt_digest);
      ASSERT_TRUE(got.ok()) << got.status();
      EXPECT_EQ(*got, ckpt_bytes);
      break;
    }
    v1::ReportResultRequest rep;
    *rep.mutable_lease() = a.lease();
    rep.set_outcome(v1::ReportResultRequest::SUCCEEDED);
    if (a.kind() == v1::COLLECT) {
      auto d = rpc::UploadBytes(*client_, "r6 dataset", "dataset", &a.lease());
      ASSERT_TRUE(d.ok()) << d.status();
      auto* o = rep.add_outputs();
      o->set_name("dataset");
      o->set_digest(*d);
    } else {
      train_job = a.lease().job_id();
      auto d = rpc::UploadBytes(*client_, ckpt_bytes, "checkpoint", &a.lease());
      ASSERT_TRUE(d.ok()) << d.status();
      ckpt_digest = *d;
      v1::CommitCheckpointRequest c;
      *c.mutable_lease() = a.lease();
      c.set_step(10);
      c.mutable_artifact()->set_digest(*d);
      c.set_score(1.0);
      c.set_has_score(true);
      v1::CommitCheckpointResponse cr;
      ASSERT_TRUE(client_
                      ->Call(&v1::WorkerService::Stub::CommitCheckpoint, c, &cr,
                             "CommitCheckpoint")
                      .ok());
    }
    auto done = client_->ReportResult(rep);
    ASSERT_TRUE(done.ok()) << done.status();
  }
  EXPECT_FALSE(ckpt_digest.empty());
}

// End to end: the committed checkpoint is corrupted on the coordinator's
// disk after the (simulated) train job succeeded; a real mtworker with the
// training core leases the eval job, cannot fetch its input, and the job
// fails with the checkpoint's digest in its message, with no result row.
TEST_F(CorruptTest, CorruptedCheckpointFailsARealEvalJobNamingTheDigest) {
  if (!MTMARL_WORKER_RUNS_TRAIN)
    GTEST_SKIP() << "this build's mtworker does not run eval jobs";
  StartCoordinator();
  v1::SubmitRequest req;
  req.set_spec_yaml(
      "name: r6-eval\nenv: lbf\nalgorithms: [bc]\nseeds: [0]\n"
      "train_tasks: [8x8-2p-2f]\ntest_tasks: [12x12-4p-5f]\n"
      "dataset: {rollouts: 2, quality: all}\n"
      "eval: {episodes: 4, checkpoint: best, on: [test]}\n"
      "retries: {errors: 0, lost: 0}\n");
  auto sub = client_->Submit(req);
  ASSERT_TRUE(sub.ok()) << sub.status();
  v1::WorkerInfo info;
  info.set_worker_id("sim");
  info.add_queues("gpu");
  info.add_queues("cpu");
  std::string ckpt_digest;
  // The simulated worker runs collect, then train (commits a checkpoint).
  for (int step = 0; step < 2; ++step) {
    v1::SynchronizeRequest s;
    *s.mutable_worker() = info;
    auto r = client_->Synchronize(s);
    ASSERT_TRUE(r.ok()) << r.status();
    ASSERT_TRUE(r->has_assignment()) << "step " << step;
    const v1::Assignment& a = r->assignment();
    ASSERT_NE(a.kind(), v1::EVAL) << "step " << step;
    v1::ReportResultRequest rep;
    *rep.mutable_lease() = a.lease();
    rep.set_outcome(v1::ReportResultRequest::SUCCEEDED);
    if (a.kind() == v1::COLLECT) {
      auto d = rpc::UploadBytes(*client_, "r6 dataset", "dataset", &a.lease());
      ASSERT_TRUE(d.ok()) << d.status();
      auto* o = rep.add_outputs();
      o->set_name("dataset");
      o->set_digest(*d);
    } else {
      auto d = rpc::UploadBytes(*client_, std::string(64 << 10, 'c'),
                                "checkpoint", &a.lease());
      ASSERT_TRUE(d.ok()) << d.status();
      ckpt_digest = *d;
      v1::CommitCheckpointRequest c;
      *c.mutable_lease() = a.lease();
      c.set_step(10);
      c.mutable_artifact()->set_digest(*d);
      c.set_score(1.0);
      c.set_has_score(true);
      v1::CommitCheckpointResponse cr;
      ASSERT_TRUE(client_
                      ->Call(&v1::WorkerService::Stub::CommitCheckpoint, c, &cr,
                             "CommitCheckpoint")
                      .ok());
    }
    ASSERT_TRUE(client_->ReportResult(rep).ok());
  }
  ASSERT_FALSE(ckpt_digest.empty());
  FlipByte(BlobPath(root_ + "/coord", ckpt_digest), 1000);
  ASSERT_TRUE(StartWorker(&worker_, addr_, "w0", root_ + "/cache",
                          root_ + "/w0.log", "gpu,cpu"));
  json eval;
  ASSERT_TRUE(e2e::WaitFor(
      [&] {
        eval = CtlAt(addr_, {"jobs", "--kind", "eval"});
        return eval.is_array() && eval.size() == 1 &&
               eval[0]["state"] == "FAILED";
      },
      120))
      << eval.dump() << Tail(root_ + "/w0.log");
  json d = CtlAt(addr_, {"job", eval[0]["job"].get<std::string>()});
  ASSERT_TRUE(d.is_object());
  const std::string hex = ckpt_digest.substr(ckpt_digest.find(':') + 1, 16);
  ASSERT_FALSE(d["attempts"].empty()) << d.dump();
  EXPECT_EQ(d["attempts"][0].value("worker_id", ""), "w0") << d.dump();
  EXPECT_THAT(d["attempts"][0].value("message", ""), HasSubstr(hex))
      << d.dump();
  // No result row from the failed eval (mtctl exits 1 when none exists).
  e2e::RunResult res = e2e::RunProgram(
      {e2e::Bin("mtctl"), "--coordinator", addr_, "results", "--raw"});
  EXPECT_EQ(res.exit_code, 1) << res.out;
  EXPECT_THAT(res.err, HasSubstr("no eval job has finished yet")) << res.err;
}

TEST_F(CorruptTest, UploadWithWrongBytesIsDataLossAndNotStored) {
  StartCoordinator();
  // The digest of "good bytes", the data of something else.
  auto real = rpc::UploadBytes(*client_, "good bytes", "test");
  ASSERT_TRUE(real.ok());
  const std::string claimed =
      "sha256:" + std::string("ab") + std::string(62, '1');
  auto ctx = client_->Context();
  v1::UploadResponse resp;
  auto writer = client_->artifacts().Upload(ctx.get(), &resp);
  v1::UploadChunk chunk;
  chunk.set_digest(claimed);
  chunk.set_total_size(9);
  chunk.set_write_offset(0);
  chunk.set_data("bad bytes");
  chunk.set_finish(true);
  chunk.set_kind("test");
  writer->Write(chunk);
  writer->WritesDone();
  const grpc::Status st = writer->Finish();
  EXPECT_EQ(st.error_code(), grpc::StatusCode::DATA_LOSS) << st.error_message();
  EXPECT_FALSE(Exists(BlobPath(root_ + "/coord", claimed)));
  auto get = rpc::DownloadBytes(*client_, claimed);
  EXPECT_FALSE(get.ok());
}

TEST_F(CorruptTest, CorruptedDatasetChunksFailVerifyNamingTheChunk) {
  if (::access(e2e::Bin("mtdata").c_str(), X_OK) != 0)
    GTEST_SKIP() << "mtdata is not built";
  const std::string ds = root_ + "/ds";
  e2e::RunResult c = e2e::RunProgram(
      {e2e::Bin("mtdata"), "collect", "lbf/8x8-2p-2f", "--rollouts", "4",
       "--seed", "0", "--out", ds, "--episodes-per-rollout", "4",
       "--reference-episodes", "8", "--quiet"},
      120);
  ASSERT_EQ(c.exit_code, 0) << c.err;
  e2e::RunResult v = e2e::RunProgram({e2e::Bin("mtdata"), "verify", ds});
  ASSERT_EQ(v.exit_code, 0) << v.err;
  // The chunk files: every regular file except the manifest.
  std::vector<std::string> chunks;
  std::function<void(const std::string&)> walk = [&](const std::string& d) {
    DIR* dir = ::opendir(d.c_str());
    if (dir == nullptr) return;
    while (dirent* e = ::readdir(dir)) {
      const std::string n = e->d_name;
      if (n == "." || n == "..") continue;
      const std::string p = d + "/" + n;
      struct stat st;
      if (::stat(p.c_str(), &st) != 0) continue;
      if (S_ISDIR(st.st_mode))
        walk(p);
      else if (n[0] != '.' && n.find("manifest") == std::string::npos &&
               n.find(".json") == std::string::npos && st.st_size > 8)
        chunks.push_back(p);
    }
    ::closedir(dir);
  };
  walk(ds);
  ASSERT_GE(chunks.size(), 2u);
  std::sort(chunks.begin(), chunks.end());
  const std::string a = chunks.front(), b = chunks.back();
  const std::string a_good = ReadFile(a).value_or("");
  FlipByte(a, a_good.size() / 2);
  v = e2e::RunProgram({e2e::Bin("mtdata"), "verify", ds});
  EXPECT_NE(v.exit_code, 0);
  const std::string a_rel = a.substr(ds.size() + 1);
  EXPECT_THAT(v.out + v.err, HasSubstr(a_rel)) << v.out << v.err;
  std::ofstream(a, std::ios::binary | std::ios::trunc) << a_good;
  Truncate(b);
  v = e2e::RunProgram({e2e::Bin("mtdata"), "verify", ds});
  EXPECT_NE(v.exit_code, 0);
  EXPECT_THAT(v.out + v.err, HasSubstr(b.substr(ds.size() + 1)))
      << v.out << v.err;
}

}  // namespace
}  // namespace mtmarl::rel
