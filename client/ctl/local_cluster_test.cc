#include "client/ctl/local_cluster.h"

#include <sys/stat.h>
#include <unistd.h>

#include <chrono>
#include <fstream>

#include "common/file_util.h"
#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl::ctl {
namespace {

using ::mtmarl::testing::StatusIs;
using ::testing::HasSubstr;

std::string WriteScript(const std::string& dir, const std::string& name,
                        const std::string& body) {
  const std::string path = dir + "/" + name;
  std::ofstream(path) << "#!/bin/sh\n" << body;
  ::chmod(path.c_str(), 0755);
  return path;
}

TEST(LocalClusterTest, SpawnLogsAndStopsGracefully) {
  ASSERT_OK_AND_ASSIGN(std::string dir, MakeTempDir("lc"));
  const std::string script =
      WriteScript(dir, "polite",
                  "trap 'echo got-term; exit 0' TERM\necho started\n"
                  "while true; do sleep 0.05; done\n");
  ASSERT_OK_AND_ASSIGN(int pid, SpawnDaemon({script}, dir + "/polite.log"));
  EXPECT_GT(pid, 0);
  for (int i = 0;
       i < 100 &&
       FileTail(dir + "/polite.log", 100).find("started") == std::string::npos;
       ++i) {
    usleep(20000);
  }
  EXPECT_TRUE(ProcessAlive(pid, ""));
  EXPECT_TRUE(ProcessAlive(pid, "polite"));  // script: argv[1] matches
  EXPECT_FALSE(ProcessAlive(pid, "not-this-program"));
  ASSERT_OK(StopProcess(pid, "", 5));
  EXPECT_FALSE(ProcessAlive(pid, ""));
  EXPECT_THAT(FileTail(dir + "/polite.log", 100), HasSubstr("got-term"));
  RemoveAll(dir).IgnoreError();
}

TEST(LocalClusterTest, StubbornProcessIsKilledAfterGrace) {
  ASSERT_OK_AND_ASSIGN(std::string dir, MakeTempDir("lc"));
  const std::string script = WriteScript(
      dir, "stubborn", "trap '' TERM\nwhile true; do sleep 0.05; done\n");
  ASSERT_OK_AND_ASSIGN(int pid, SpawnDaemon({script}, dir + "/s.log"));
  usleep(100000);
  const auto t0 = std::chrono::steady_clock::now();
  ASSERT_OK(StopProcess(pid, "", 0.5));
  const double secs =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0)
          .count();
  EXPECT_FALSE(ProcessAlive(pid, ""));
  EXPECT_GE(secs, 0.45);
  RemoveAll(dir).IgnoreError();
}

TEST(LocalClusterTest, ExecFailureIsAnError) {
  EXPECT_THAT(
      SpawnDaemon({"/nonexistent/mtcoord"}, "/tmp/x.log"),
      StatusIs(absl::StatusCode::kNotFound, HasSubstr("build it first")));
}

TEST(LocalClusterTest, FreePortIsBindable) {
  ASSERT_OK_AND_ASSIGN(int port, PickFreePort());
  EXPECT_GT(port, 1024);
  EXPECT_LT(port, 65536);
}

// A fake coordinator and worker (shell scripts named mtcoord / mtworker) let
// the up/down bookkeeping be tested without the real programs.
TEST(LocalClusterTest, UpWritesAddressAndPidsDownStopsEverything) {
  ASSERT_OK_AND_ASSIGN(std::string dir, MakeTempDir("lc"));
  const std::string bin = dir + "/bin";
  ASSERT_OK(MakeDirs(bin));
  const std::string loop =
      "trap 'exit 0' TERM\nwhile true; do sleep 0.05; done\n";
  WriteScript(bin, "mtcoord", "echo coord \"$@\"\n" + loop);
  WriteScript(bin, "mtworker", "echo worker \"$@\"\n" + loop);
  LocalClusterConfig config;
  config.data_dir = dir + "/data";
  config.bin_dir = bin;
  config.cpu_workers = 2;
  config.gpu_workers = 1;
  int probes = 0;
  auto probe = [&](const std::string& address) {
    ++probes;
    return probes < 3 ? absl::UnavailableError("not yet") : absl::OkStatus();
  };
  ASSERT_OK_AND_ASSIGN(ClusterInfo info, StartLocalCluster(config, probe));
  EXPECT_FALSE(info.already_running);
  EXPECT_THAT(info.address, ::testing::StartsWith("127.0.0.1:"));
  ASSERT_EQ(info.processes.size(), 4u);
  ASSERT_OK_AND_ASSIGN(std::string addr,
                       ReadFile(config.data_dir + "/coordinator.addr"));
  EXPECT_EQ(addr, info.address + "\n");
  ASSERT_OK_AND_ASSIGN(std::string pid_text,
                       ReadFile(config.data_dir + "/pids/mtworker-cpu-1.pid"));
  EXPECT_GT(std::stoi(pid_text), 0);
  for (int i = 0;
       i < 100 &&
       FileTail(config.data_dir + "/logs/mtworker-gpu-0.log", 500).empty();
       ++i) {
    usleep(20000);
  }
  EXPECT_THAT(FileTail(config.data_dir + "/logs/mtworker-gpu-0.log", 500),
              HasSubstr("--coordinator " + info.address + " --queue gpu"));
  ASSERT_OK_AND_ASSIGN(ClusterInfo again, ReadLocalCluster(config.data_dir));
  EXPECT_EQ(again.address, info.address);
  for (const auto& p : again.processes) EXPECT_TRUE(p.alive) << p.name;
  // A second `up` finds the live cluster and starts nothing.
  ASSERT_OK_AND_ASSIGN(ClusterInfo second, StartLocalCluster(config, probe));
  EXPECT_TRUE(second.already_running);
  EXPECT_EQ(second.address, info.address);
  ASSERT_OK(StopLocalCluster(config.data_dir, 2));
  for (const auto& p : again.processes)
    EXPECT_FALSE(ProcessAlive(p.pid, "")) << p.name;
  EXPECT_FALSE(ReadFile(config.data_dir + "/coordinator.addr").ok());
  EXPECT_FALSE(ReadFile(config.data_dir + "/pids/mtcoord.pid").ok());
  EXPECT_THAT(ReadLocalCluster(config.data_dir),
              StatusIs(absl::StatusCode::kNotFound));
  // Logs stay for post-mortems.
  EXPECT_THAT(FileTail(config.data_dir + "/logs/mtcoord.log", 500),
              HasSubstr("--listen 127.0.0.1:"));
  ASSERT_OK(StopLocalCluster(config.data_dir, 2));  // idempotent
  RemoveAll(dir).IgnoreError();
}

// `up` with a dead worker restarts just that worker: the coordinator keeps
// its pid and port (a new one would cut the live workers off). `down` also
// stops a worker started by hand against the cluster's coordinator, and
// leaves one pointed elsewhere alone.
TEST(LocalClusterTest, UpRestartsDeadWorkersAndDownStopsHandStartedOnes) {
  ASSERT_OK_AND_ASSIGN(std::string dir, MakeTempDir("lc"));
  const std::string bin = dir + "/bin";
  ASSERT_OK(MakeDirs(bin));
  const std::string loop =
      "trap 'exit 0' TERM\nwhile true; do sleep 0.05; done\n";
  // The fake coordinator holds its --listen port, as mtcoord does: a free
  // port nobody binds could be handed to a concurrent test's coordinator,
  // whose workers FindWorkersOf would then count as this cluster's.
  WriteScript(bin, "mtcoord",
              "python3 -c 'import socket, sys, time\n"
              "host, port = sys.argv[sys.argv.index(\"--listen\") + "
              "1].rsplit(\":\", 1)\n"
              "s = socket.socket()\n"
              "s.bind((host, int(port)))\n"
              "s.listen(1)\n"
              "while True: time.sleep(1)' \"$@\" &\n"
              "holder=$!\n"
              "trap 'kill $holder; exit 0' TERM\n"
              "while true; do sleep 0.05; done\n");
  const std::string worker = WriteScript(bin, "mtworker", loop);
  LocalClusterConfig config;
  config.data_dir = dir + "/data";
  config.bin_dir = bin;
  config.cpu_workers = 2;
  config.gpu_workers = 0;
  auto probe = [](const std::string&) { return absl::OkStatus(); };
  ASSERT_OK_AND_ASSIGN(ClusterInfo info, StartLocalCluster(config, probe));
  ASSERT_EQ(info.processes.size(), 3u);
  const ProcessInfo coord = info.processes[0];
  ASSERT_EQ(coord.name, "mtcoord");
  const ProcessInfo dead = info.processes[1], live = info.processes[2];
  ASSERT_OK(StopProcess(dead.pid, "mtworker", 2));

  ASSERT_OK_AND_ASSIGN(ClusterInfo again, StartLocalCluster(config, probe));
  EXPECT_TRUE(again.already_running);
  EXPECT_EQ(again.address, info.address);
  EXPECT_EQ(again.restarted, std::vector<std::string>{dead.name});
  ASSERT_EQ(again.processes.size(), 3u);
  EXPECT_EQ(again.processes[0].pid, coord.pid);
  EXPECT_EQ(again.processes[2].pid, live.pid);
  EXPECT_NE(again.processes[1].pid, dead.pid);
  EXPECT_EQ(again.processes[1].argv, dead.argv);
  EXPECT_TRUE(ProcessAlive(again.processes[1].pid, "mtworker"));
  ASSERT_OK_AND_ASSIGN(ClusterInfo read, ReadLocalCluster(config.data_dir));
  EXPECT_EQ(read.processes[1].pid, again.processes[1].pid);

  ASSERT_OK_AND_ASSIGN(
      int by_hand,
      SpawnDaemon({worker, "--coordinator", info.address, "--queue", "cpu"},
                  dir + "/by-hand.log"));
  ASSERT_OK_AND_ASSIGN(
      int elsewhere,
      SpawnDaemon({worker, "--coordinator", "127.0.0.1:1", "--queue", "cpu"},
                  dir + "/elsewhere.log"));
  EXPECT_EQ(FindWorkersOf(info.address).size(), 3u);  // 2 own + 1 by hand
  std::vector<int> also;
  ASSERT_OK(StopLocalCluster(config.data_dir, 2, &also));
  EXPECT_EQ(also, std::vector<int>{by_hand});
  EXPECT_FALSE(ProcessAlive(by_hand, ""));
  EXPECT_FALSE(ProcessAlive(coord.pid, ""));
  EXPECT_TRUE(ProcessAlive(elsewhere, "mtworker"));
  ASSERT_OK(StopProcess(elsewhere, "mtworker", 2));
  RemoveAll(dir).IgnoreError();
}

}  // namespace
}  // namespace mtmarl::ctl
