// Disk full and read-only data dir (docs/reliability.md): mtcoord runs on a
// file system mounted by the test (root only; skipped otherwise).
// - DiskTest (an 8 MiB tmpfs): the file system fills up; or it is read-only
//   when mtcoord starts (remounted while mtcoord is stopped: Linux refuses to
//   remount read-only while files are open for writing).
// - ExtFsTest (ext4 on a loop device, errors=remount-ro): the file system
//   turns read-only UNDER a running coordinator (the kernel's ext4 error
//   path, triggered through /sys/fs/ext4/<dev>/trigger_fs_error, exactly what
//   a failing disk does).
// In every case writes are refused with a clear error (naming the data dir
// and the fix) while reads (status, jobs, job, workers, health) keep working;
// once the file system is writable again the coordinator accepts writes and
// the index passes `mtcoord check`.
#include <fcntl.h>
#include <signal.h>
#include <sys/mount.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <thread>

#include "common/file_util.h"
#include "gmock/gmock.h"
#include "grpcpp/generic/generic_stub.h"
#include "grpcpp/grpcpp.h"
#include "gtest/gtest.h"
#include "tests/reliability/rel_util.h"

namespace mtmarl::rel {
namespace {

using json = nlohmann::json;
using ::testing::AllOf;
using ::testing::AnyOf;
using ::testing::HasSubstr;
using ::testing::Not;

std::string SweepYaml(const std::string& name, int rollouts) {
  return "name: " + name +
         "\nenv: lbf\nalgorithms: [bc]\nseeds: [0, 1, 2]\n"
         "train_tasks: [8x8-2p-2f]\ntest_tasks: [12x12-4p-5f]\n"
         "dataset: {rollouts: " +
         std::to_string(rollouts) +
         ", quality: all}\n"
         // One episode per rollout keeps the collect jobs small (the
         // sweep default is the paper's 128; the file systems under test
         // are a few MiB).
         "collect: {episodes_per_rollout: 1}\n";
}

// grpc.health.v1.Health/Check of the whole server: "SERVING",
// "NOT_SERVING", or the gRPC error.
std::string HealthStatus(const std::string& addr) {
  auto channel = grpc::CreateChannel(addr, grpc::InsecureChannelCredentials());
  grpc::GenericStub stub(channel);
  grpc::ClientContext ctx;
  ctx.set_deadline(std::chrono::system_clock::now() + std::chrono::seconds(10));
  grpc::CompletionQueue cq;
  grpc::Slice empty("");
  grpc::ByteBuffer req(&empty, 1);
  auto call =
      stub.PrepareUnaryCall(&ctx, "/grpc.health.v1.Health/Check", req, &cq);
  call->StartCall();
  grpc::ByteBuffer resp;
  grpc::Status status;
  int tag = 1;
  call->Finish(&resp, &status, &tag);
  void* got = nullptr;
  bool ok = false;
  cq.Next(&got, &ok);
  cq.Shutdown();
  while (cq.Next(&got, &ok)) {
  }
  if (!status.ok()) return "error: " + status.error_message();
  std::vector<grpc::Slice> slices;
  (void)resp.Dump(&slices);
  std::string bytes;
  for (const auto& s : slices)
    bytes.append(reinterpret_cast<const char*>(s.begin()), s.size());
  // HealthCheckResponse{status = 1 (SERVING) | 2 (NOT_SERVING)}.
  if (bytes == std::string("\x08\x01", 2)) return "SERVING";
  if (bytes == std::string("\x08\x02", 2)) return "NOT_SERVING";
  return "unknown response";
}

// The refusal of a write: non-zero exit, the data dir and the fix named,
// not mistaken for an unreachable coordinator.
void ExpectRefusedAsReadOnly(const e2e::RunResult& r, const std::string& dir,
                             const std::string& what) {
  EXPECT_NE(r.exit_code, 0) << what << ": " << r.out;
  EXPECT_THAT(r.err, AllOf(HasSubstr("read-only"), HasSubstr(dir),
                           HasSubstr("writable"), HasSubstr("restart mtcoord")))
      << what;
  EXPECT_THAT(r.err,
              Not(AnyOf(HasSubstr("cannot reach"), HasSubstr("unreachable"))))
      << what;
}

// Shared helpers of both fixtures: a coordinator on `data_` under `root_`.
class CoordOnMountTest : public ::testing::Test {
 protected:
  bool MakeRoot() {
    auto dir = MakeTempDir("rel-disk");
    if (!dir.ok()) return false;
    root_ = *dir;
    ::setenv("HOME", root_.c_str(), 1);
    mnt_ = root_ + "/mnt";
    data_ = mnt_ + "/coord";
    return MakeDirs(mnt_).ok();
  }
  bool StartCoordinator(const std::string& log,
                        const std::string& listen = "127.0.0.1:0") {
    addr_ =
        StartCoord(&coord_, data_, listen, root_ + "/" + log, FastCoordFlags());
    return !addr_.empty();
  }
  int StopCoordinator() {
    coord_.Signal(SIGTERM);
    return coord_.Wait(20);
  }

  e2e::RunResult Submit(const std::string& name, int rollouts,
                        bool dry_run = false) {
    const std::string file = root_ + "/" + name + ".yaml";
    std::ofstream(file) << SweepYaml(name, rollouts);
    e2e::RunResult r;
    if (dry_run) {
      CtlAt(addr_, {"submit", "--dry-run", file}, &r);
    } else {
      CtlAt(addr_, {"submit", file}, &r);
    }
    return r;
  }

  // Reads still answer: every read-only command exits 0 with data.
  void ExpectReadsWork(const std::string& sweep, size_t num_jobs) {
    e2e::RunResult r;
    json jobs = CtlAt(addr_, {"jobs", "--sweep", sweep}, &r);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    ASSERT_TRUE(jobs.is_array());
    EXPECT_EQ(jobs.size(), num_jobs);
    json st = CtlAt(addr_, {"status"}, &r);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    json job = CtlAt(addr_, {"job", jobs[0]["job"].get<std::string>()}, &r);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    EXPECT_TRUE(job.is_object());
    CtlAt(addr_, {"workers"}, &r);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    EXPECT_EQ(HealthStatus(addr_), "SERVING");
  }

  // Every admin write of mtctl is refused as read-only.
  void ExpectAdminWritesRefused(const std::string& sweep) {
    ExpectRefusedAsReadOnly(Submit("during", 7), data_, "submit");
    // (retry is not here: with no ended job it changes nothing and answers
    // "0 affected" without writing.)
    for (const char* verb : {"cancel", "pause", "resume"}) {
      e2e::RunResult r;
      CtlAt(addr_, {verb, sweep}, &r);
      ExpectRefusedAsReadOnly(r, data_, verb);
    }
  }

  e2e::RunResult Check() {
    return e2e::RunProgram({e2e::Bin("mtcoord"), "check", "--data-dir", data_},
                           60);
  }

  // Waits up to 30 s for worker w0's log to report a write refused as
  // read-only (it retries and keeps running).
  void ExpectWorkerSeesReadOnly() {
    const std::string log = root_ + "/w0.log";
    ASSERT_TRUE(e2e::WaitFor(
        [&] {
          return ReadFile(log).value_or("").find("read-only") !=
                 std::string::npos;
        },
        30))
        << Tail(log);
  }

  std::string root_, mnt_, data_, addr_;
  Child coord_;
};

class DiskTest : public CoordOnMountTest {
 protected:
  void SetUp() override {
    if (::geteuid() != 0) GTEST_SKIP() << "mounting a tmpfs needs root";
    ASSERT_TRUE(MakeRoot());
    if (::mount("tmpfs", mnt_.c_str(), "tmpfs", 0, "size=8m") != 0)
      GTEST_SKIP() << "cannot mount a tmpfs here: " << std::strerror(errno);
    mounted_ = true;
    ASSERT_TRUE(StartCoordinator("coord.log")) << Tail(root_ + "/coord.log");
  }
  void TearDown() override {
    coord_.Signal(SIGTERM);
    coord_.Wait(15);
    worker_.Signal(SIGKILL);
    if (mounted_) {
      ::mount(nullptr, mnt_.c_str(), nullptr, MS_REMOUNT, "size=8m");
      ::umount2(mnt_.c_str(), MNT_DETACH);
    }
    if (!HasFailure()) (void)RemoveAll(root_);
  }
  void Remount(bool read_only) {
    ASSERT_EQ(::mount(nullptr, mnt_.c_str(), nullptr,
                      MS_REMOUNT | (read_only ? MS_RDONLY : 0), nullptr),
              0)
        << std::strerror(errno);
  }

  // Submits the "before" sweep; returns its id and job count.
  void SubmitBefore(std::string* sweep, size_t* num_jobs) {
    e2e::RunResult ok = Submit("before", 5);
    ASSERT_EQ(ok.exit_code, 0) << ok.err;
    const json sub = json::parse(ok.out, nullptr, false);
    *sweep = sub.value("sweep_id", "");
    *num_jobs = sub.value("new_jobs", 0);
    ASSERT_FALSE(sweep->empty());
    ASSERT_GT(*num_jobs, 0u);
  }

  bool mounted_ = false;
  Child worker_;
};

TEST_F(DiskTest, FullDiskRefusesWritesClearlyAndKeepsServingReads) {
  std::string sweep;
  size_t num_jobs = 0;
  ASSERT_NO_FATAL_FAILURE(SubmitBefore(&sweep, &num_jobs));
  // Fill the file system.
  {
    std::ofstream fill(mnt_ + "/filler", std::ios::binary);
    std::string mb(1 << 20, 'x');
    while (fill.write(mb.data(), mb.size())) {
    }
  }
  {
    std::ofstream fill(mnt_ + "/filler2", std::ios::binary);
    std::string kb(4096, 'x');
    while (fill.write(kb.data(), kb.size()) && fill.flush()) {
    }
  }
  // A bigger sweep cannot be written.
  e2e::RunResult full = Submit("during", 7);
  EXPECT_NE(full.exit_code, 0) << full.out;
  EXPECT_THAT(full.err, AnyOf(HasSubstr("disk"), HasSubstr("space"),
                              HasSubstr("full"), HasSubstr("SQLITE_FULL")))
      << full.err;
  EXPECT_EQ(full.err.find("cannot reach"), std::string::npos) << full.err;
  std::printf("disk full: submit exit %d: %s", full.exit_code,
              full.err.c_str());
  EXPECT_TRUE(coord_.Alive()) << Tail(root_ + "/coord.log");
  ExpectReadsWork(sweep, num_jobs);
  // Space back: writes work again.
  ASSERT_EQ(::unlink((mnt_ + "/filler").c_str()), 0);
  ASSERT_EQ(::unlink((mnt_ + "/filler2").c_str()), 0);
  e2e::RunResult after = Submit("after", 9);
  EXPECT_EQ(after.exit_code, 0) << after.err;
  EXPECT_EQ(StopCoordinator(), 0);
  e2e::RunResult check = Check();
  EXPECT_EQ(check.exit_code, 0) << check.out << check.err;
}

// A data dir that is read-only when mtcoord starts (cleanly stopped before):
// mtcoord serves it read-only. Reads and health answer; every admin write is
// refused (FAILED_PRECONDITION: exit 1 with the data dir and the fix); a dry
// run still validates; a worker is told UNAVAILABLE and waits (it neither
// exits nor gets work); `mtcoord check` works on the read-only dir. Once the
// file system is writable and mtcoord restarts, the waiting worker runs the
// jobs and writes work again.
TEST_F(DiskTest, ReadOnlyDataDirKeepsServingReads) {
  std::string sweep;
  size_t num_jobs = 0;
  ASSERT_NO_FATAL_FAILURE(SubmitBefore(&sweep, &num_jobs));
  const auto states_before = JobStates(addr_, sweep);
  ASSERT_EQ(StopCoordinator(), 0);
  ASSERT_NO_FATAL_FAILURE(Remount(true));
  ASSERT_TRUE(StartCoordinator("coord-ro.log"))
      << Tail(root_ + "/coord-ro.log");
  EXPECT_THAT(ReadFile(root_ + "/coord-ro.log").value_or(""),
              AllOf(HasSubstr("read-only"), HasSubstr("serving READ-ONLY")));
  ExpectReadsWork(sweep, num_jobs);
  e2e::RunResult dry = Submit("dry", 7, /*dry_run=*/true);
  EXPECT_EQ(dry.exit_code, 0) << dry.err;
  ExpectAdminWritesRefused(sweep);
  e2e::RunResult refused = Submit("during", 7);
  std::printf("read-only: submit exit %d: %s", refused.exit_code,
              refused.err.c_str());

  // A worker gets UNAVAILABLE, keeps retrying, gets no job.
  ASSERT_TRUE(StartWorker(&worker_, addr_, "w0", root_ + "/cache-w0",
                          root_ + "/w0.log"));
  ASSERT_NO_FATAL_FAILURE(ExpectWorkerSeesReadOnly());
  EXPECT_TRUE(worker_.Alive()) << Tail(root_ + "/w0.log");
  EXPECT_EQ(JobStates(addr_, sweep), states_before);
  json workers = CtlAt(addr_, {"workers"});
  EXPECT_TRUE(workers.is_array() && workers.empty()) << workers.dump();

  // `mtcoord check` reads the read-only index too.
  e2e::RunResult check = Check();
  EXPECT_EQ(check.exit_code, 0) << check.out << check.err;
  EXPECT_TRUE(coord_.Alive()) << Tail(root_ + "/coord-ro.log");

  // Writable again: restart on the same address; the waiting worker runs.
  const std::string addr = addr_;
  ASSERT_EQ(StopCoordinator(), 0);
  ASSERT_NO_FATAL_FAILURE(Remount(false));
  ASSERT_TRUE(StartCoordinator("coord-rw.log", addr))
      << Tail(root_ + "/coord-rw.log");
  EXPECT_EQ(Submit("after", 9).exit_code, 0);
  EXPECT_TRUE(e2e::WaitFor(
      [&] {
        for (const auto& [job, state] : JobStates(addr_, sweep))
          if (state == "SUCCEEDED") return true;
        return false;
      },
      90))
      << Tail(root_ + "/w0.log");
  EXPECT_TRUE(worker_.Alive());
  worker_.Signal(SIGKILL);
  ASSERT_EQ(StopCoordinator(), 0);
  check = Check();
  EXPECT_EQ(check.exit_code, 0) << check.out << check.err;
}

// The coordinator was killed (-9): the index's WAL still holds committed
// transactions. On a read-only data dir they are read through the WAL (its
// -shm exists), not silently skipped.
TEST_F(DiskTest, ReadOnlyAfterACrashReadsThroughTheWal) {
  std::string sweep;
  size_t num_jobs = 0;
  ASSERT_NO_FATAL_FAILURE(SubmitBefore(&sweep, &num_jobs));
  coord_.Signal(SIGKILL);
  struct stat wal;
  ASSERT_EQ(::stat((data_ + "/index.db-wal").c_str(), &wal), 0);
  ASSERT_GT(wal.st_size, 0) << "the WAL was merged; nothing to show";
  ASSERT_NO_FATAL_FAILURE(Remount(true));
  ASSERT_TRUE(StartCoordinator("coord-ro.log"))
      << Tail(root_ + "/coord-ro.log");
  EXPECT_THAT(ReadFile(root_ + "/coord-ro.log").value_or(""),
              HasSubstr("reading through its WAL"));
  ExpectReadsWork(sweep, num_jobs);
  ExpectRefusedAsReadOnly(Submit("during", 7), data_, "submit");
  e2e::RunResult check = Check();
  EXPECT_EQ(check.exit_code, 0) << check.out << check.err;
  ASSERT_EQ(StopCoordinator(), 0);
  ASSERT_NO_FATAL_FAILURE(Remount(false));
  ASSERT_TRUE(StartCoordinator("coord-rw.log"))
      << Tail(root_ + "/coord-rw.log");
  EXPECT_EQ(JobStates(addr_, sweep).size(), num_jobs);
  EXPECT_EQ(Submit("after", 9).exit_code, 0);
}

// Read-only and not servable: an index of another schema version (here an
// empty file, schema 0: it would need migration 1) or no index at all.
// mtcoord exits non-zero at once with the path and the fix, changing nothing.
TEST_F(DiskTest, ReadOnlyDataDirThatNeedsAMigrationIsRefusedClearly) {
  const std::string old_dir = mnt_ + "/old", none_dir = mnt_ + "/none";
  ASSERT_TRUE(MakeDirs(old_dir).ok());
  ASSERT_TRUE(MakeDirs(none_dir).ok());
  ASSERT_TRUE(WriteFileAtomic(old_dir + "/index.db", "").ok());
  ASSERT_EQ(StopCoordinator(), 0);
  ASSERT_NO_FATAL_FAILURE(Remount(true));
  e2e::RunResult r = e2e::RunProgram(
      {e2e::Bin("mtcoord"), "--data-dir", old_dir, "--listen", "127.0.0.1:0"},
      30);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.exit_code, -9) << "mtcoord hung on a read-only data dir";
  EXPECT_THAT(
      r.err,
      AllOf(HasSubstr(old_dir + "/index.db"), HasSubstr("schema version 0"),
            HasSubstr("read-only"), HasSubstr("cannot be migrated")))
      << r.err;
  std::printf("needs migration: exit %d: %s", r.exit_code, r.err.c_str());
  r = e2e::RunProgram(
      {e2e::Bin("mtcoord"), "--data-dir", none_dir, "--listen", "127.0.0.1:0"},
      30);
  EXPECT_NE(r.exit_code, 0);
  EXPECT_NE(r.exit_code, -9);
  EXPECT_THAT(r.err, AllOf(HasSubstr("no index at " + none_dir),
                           HasSubstr("read-only")))
      << r.err;
  ASSERT_NO_FATAL_FAILURE(Remount(false));
  struct stat st;
  ASSERT_EQ(::stat((old_dir + "/index.db").c_str(), &st), 0);
  EXPECT_EQ(st.st_size, 0) << "the refused index was modified";
}

// ---------------------------------------------------------------- ext4

// A shell command line (PATH lookup of the system tools).
e2e::RunResult Sh(const std::string& cmd, int timeout_s = 120) {
  return e2e::RunProgram({"/bin/sh", "-c", cmd}, timeout_s);
}
bool HaveTool(const std::string& name) {
  return Sh("command -v " + name).exit_code == 0;
}

class ExtFsTest : public CoordOnMountTest {
 protected:
  void SetUp() override {
    if (::geteuid() != 0) GTEST_SKIP() << "loop devices need root";
    for (const char* tool : {"mkfs.ext4", "losetup", "e2fsck"})
      if (!HaveTool(tool)) GTEST_SKIP() << tool << " is not installed";
    ASSERT_TRUE(MakeRoot());
    image_ = root_ + "/fs.img";
    e2e::RunResult r =
        Sh("truncate -s 64M " + image_ + " && mkfs.ext4 -q -F " + image_);
    if (r.exit_code != 0) GTEST_SKIP() << "mkfs.ext4 failed: " << r.err;
    r = Sh("losetup -f --show " + image_);
    if (r.exit_code != 0) GTEST_SKIP() << "no loop device: " << r.err;
    loop_ = r.out.substr(0, r.out.find('\n'));
    if (!Mount()) GTEST_SKIP() << "cannot mount " << loop_;
    trigger_ = "/sys/fs/ext4/" + loop_.substr(loop_.rfind('/') + 1) +
               "/trigger_fs_error";
    if (::access(trigger_.c_str(), W_OK) != 0)
      GTEST_SKIP() << trigger_ << " is not available in this kernel";
    ASSERT_TRUE(StartCoordinator("coord.log")) << Tail(root_ + "/coord.log");
  }
  void TearDown() override {
    worker_.Signal(SIGKILL);
    coord_.Signal(SIGTERM);
    coord_.Wait(15);
    if (mounted_) Unmount();
    if (!loop_.empty()) (void)Sh("losetup -d " + loop_);
    if (!HasFailure() && !root_.empty()) (void)RemoveAll(root_);
  }
  bool Mount() {
    mounted_ = ::mount(loop_.c_str(), mnt_.c_str(), "ext4", 0,
                       "errors=remount-ro") == 0;
    return mounted_;
  }
  void Unmount() {
    if (::umount(mnt_.c_str()) != 0) ::umount2(mnt_.c_str(), MNT_DETACH);
    mounted_ = false;
  }

  std::string image_, loop_, trigger_;
  bool mounted_ = false;
  Child worker_;
};

// The file system turns read-only (ext4 error -> emergency read-only) while
// mtcoord runs and a worker is collecting. Writes are refused with the
// read-only message (admin: exit 1; the worker: UNAVAILABLE, it keeps its
// work and retries), reads keep working, the coordinator stays up. Then the
// operator's fix: stop mtcoord, unmount, e2fsck, mount, restart on the same
// address: the worker delivers, every job SUCCEEDED exactly once, the index
// passes `mtcoord check`.
TEST_F(ExtFsTest, FileSystemTurnsReadOnlyUnderARunningCoordinator) {
  const std::string file = root_ + "/long.yaml";
  std::ofstream(file) << SweepYaml("long", 1200);
  e2e::RunResult raw;
  json sub = CtlAt(addr_, {"submit", file}, &raw);
  ASSERT_TRUE(sub.is_object()) << raw.err;
  const std::string sweep = sub["sweep_id"];
  const size_t num_jobs = sub["new_jobs"];
  ASSERT_TRUE(StartWorker(&worker_, addr_, "w0", root_ + "/cache-w0",
                          root_ + "/w0.log"));
  ASSERT_TRUE(e2e::WaitFor(
      [&] {
        json j = CtlAt(addr_, {"jobs", "--sweep", sweep, "--state", "running"});
        return j.is_array() && !j.empty();
      },
      60))
      << Tail(root_ + "/w0.log");
  // What the coordinator wrote so far reaches the device (with synchronous
  // NORMAL, WAL frames not yet written back when ext4 aborts are lost, as on
  // a power cut: docs/reliability.md).
  ::sync();
  {
    std::ofstream trigger(trigger_);
    trigger << "mtmarl disk_test\n";
  }
  const std::string probe = mnt_ + "/probe";
  const int fd = ::open(probe.c_str(), O_WRONLY | O_CREAT, 0644);
  ASSERT_LT(fd, 0) << "the file system did not turn read-only";
  ASSERT_EQ(errno, EROFS);

  ExpectAdminWritesRefused(sweep);
  e2e::RunResult refused = Submit("during", 7);
  std::printf("turned read-only: submit exit %d: %s", refused.exit_code,
              refused.err.c_str());
  ExpectReadsWork(sweep, num_jobs);
  EXPECT_TRUE(coord_.Alive()) << Tail(root_ + "/coord.log");
  // The worker's heartbeats / upload are refused as read-only, it carries on.
  ASSERT_NO_FATAL_FAILURE(ExpectWorkerSeesReadOnly());
  EXPECT_TRUE(worker_.Alive()) << Tail(root_ + "/w0.log");

  // Repair and restart on the same address.
  const std::string addr = addr_;
  coord_.Signal(SIGTERM);
  coord_.Wait(20);
  Unmount();
  e2e::RunResult fsck = Sh("e2fsck -fy " + image_);
  EXPECT_LE(fsck.exit_code, 1) << fsck.out << fsck.err;
  ASSERT_TRUE(Mount());
  ASSERT_TRUE(StartCoordinator("coord-after.log", addr))
      << Tail(root_ + "/coord-after.log");
  // The cpu worker runs the collect jobs (train / eval wait for a gpu one).
  auto collect_jobs = [&] {
    std::vector<std::string> ids;
    json j = CtlAt(addr_, {"jobs", "--sweep", sweep, "--kind", "collect"});
    if (!j.is_array()) return ids;
    for (const auto& job : j) {
      if (job["state"] != "SUCCEEDED") return std::vector<std::string>{};
      ids.push_back(job["job"]);
    }
    return ids;
  };
  ASSERT_TRUE(e2e::WaitFor([&] { return !collect_jobs().empty(); }, 240))
      << CtlAt(addr_, {"jobs", "--sweep", sweep}).dump()
      << Tail(root_ + "/w0.log");
  for (const auto& job : collect_jobs()) {
    json d = CtlAt(addr_, {"job", job});
    ASSERT_TRUE(d.is_object());
    int ok = 0;
    for (const auto& a : d["attempts"]) {
      if (a["outcome"] == "EXITED_OK") ++ok;
      EXPECT_NE(a["outcome"], "FAILED") << job << ": " << a.dump();
    }
    EXPECT_EQ(ok, 1) << job << ": " << d["attempts"].dump();
    EXPECT_EQ(d["outputs"].size(), 1u) << job;
  }
  EXPECT_EQ(Submit("after", 9).exit_code, 0);
  worker_.Signal(SIGKILL);
  ASSERT_EQ(StopCoordinator(), 0);
  e2e::RunResult check = Check();
  EXPECT_EQ(check.exit_code, 0) << check.out << check.err;
}

}  // namespace
}  // namespace mtmarl::rel
