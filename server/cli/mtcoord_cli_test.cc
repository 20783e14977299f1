// Runs the real mtcoord binary: start on an ephemeral port, answer RPCs,
// drain on SIGTERM (exit 0), online backup, kill -9 + restart keeps the index
// consistent, bad flags fail with a message.
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <string>

#include "common/file_util.h"
#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "rpc/client.h"

namespace {

using ::testing::HasSubstr;

std::string Binary() {
  const char* dir = std::getenv("MTMARL_BINARY_DIR");
  return std::string(dir ? dir : ".") + "/bin/mtcoord";
}

// Starts mtcoord; returns its pid and the address it printed.
pid_t Start(const std::string& data_dir, std::string* address) {
  int pipefd[2];
  if (pipe(pipefd) != 0) return -1;
  pid_t pid = fork();
  if (pid == 0) {
    dup2(pipefd[1], 1);
    close(pipefd[0]);
    execl(Binary().c_str(), "mtcoord", "--data-dir", data_dir.c_str(),
          "--listen", "127.0.0.1:0", "--reaper-ms", "100",
          static_cast<char*>(nullptr));
    _exit(127);
  }
  close(pipefd[1]);
  FILE* out = fdopen(pipefd[0], "r");
  char line[256] = {0};
  if (!fgets(line, sizeof(line), out)) {
    fclose(out);
    return -1;
  }
  fclose(out);
  std::string s(line);
  const std::string prefix = "mtcoord listening on ";
  if (s.rfind(prefix, 0) != 0) return -1;
  *address = s.substr(prefix.size());
  while (!address->empty() &&
         (address->back() == '\n' || address->back() == '\r')) {
    address->pop_back();
  }
  return pid;
}

int RunShell(const std::string& cmd) {
  int rc = std::system(cmd.c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

TEST(MtcoordCliTest, ServesDrainsBacksUpAndSurvivesKill9) {
  ASSERT_OK_AND_ASSIGN(std::string dir,
                       mtmarl::MakeTempDir("mtcoord_cli_test"));
  const std::string data = dir + "/data";
  std::string addr;
  pid_t pid = Start(data, &addr);
  ASSERT_GT(pid, 0) << "mtcoord did not start";
  mtmarl::rpc::Config cc;
  cc.address = addr;
  ASSERT_OK_AND_ASSIGN(auto client, mtmarl::rpc::Client::Create(cc));
  ASSERT_OK_AND_ASSIGN(auto info, client->GetServerInfo());
  EXPECT_EQ(info.api_version(), "mtmarl.v1");
  EXPECT_EQ(info.schema_version(), 3);
  // A worker registers and the index is written.
  mtmarl::v1::SynchronizeRequest sync;
  sync.mutable_worker()->set_worker_id("w1");
  sync.mutable_worker()->add_queues("cpu");
  ASSERT_OK(client->Synchronize(sync));
  // Online backup while serving.
  EXPECT_EQ(RunShell(Binary() + " backup --data-dir " + data + " --out " + dir +
                     "/b.db > /dev/null"),
            0);
  // kill -9, then restart on the same data dir: index intact.
  kill(pid, SIGKILL);
  int status = 0;
  waitpid(pid, &status, 0);
  pid = Start(data, &addr);
  ASSERT_GT(pid, 0) << "mtcoord did not restart after kill -9";
  EXPECT_EQ(RunShell(Binary() + " check --data-dir " + data + " > /dev/null"),
            0);
  cc.address = addr;
  ASSERT_OK_AND_ASSIGN(client, mtmarl::rpc::Client::Create(cc));
  mtmarl::v1::ListWorkersResponse workers;
  ASSERT_OK(client->Call(&mtmarl::v1::Coordinator::Stub::ListWorkers,
                         mtmarl::v1::ListWorkersRequest(), &workers,
                         "ListWorkers"));
  ASSERT_EQ(workers.workers_size(), 1);
  EXPECT_EQ(workers.workers(0).worker_id(), "w1");
  // SIGTERM drains and exits 0.
  kill(pid, SIGTERM);
  waitpid(pid, &status, 0);
  EXPECT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0);
  mtmarl::RemoveAll(dir).IgnoreError();
}

TEST(MtcoordCliTest, BadInvocationsFailWithAMessage) {
  ASSERT_OK_AND_ASSIGN(std::string dir,
                       mtmarl::MakeTempDir("mtcoord_cli_test"));
  const std::string err = dir + "/err.txt";
  EXPECT_NE(RunShell(Binary() + " --listen 127.0.0.1:0 2> " + err), 0);
  ASSERT_OK_AND_ASSIGN(std::string text, mtmarl::ReadFile(err));
  EXPECT_THAT(text, HasSubstr("--data-dir"));
  EXPECT_NE(RunShell(Binary() + " --data-dir " + dir +
                     "/d --listen 0.0.0.0:0 2> " + err),
            0);
  ASSERT_OK_AND_ASSIGN(text, mtmarl::ReadFile(err));
  EXPECT_THAT(text, HasSubstr("without a bearer token"));
  EXPECT_NE(RunShell(Binary() + " backup --data-dir " + dir + "/none --out " +
                     dir + "/x.db 2> " + err),
            0);
  ASSERT_OK_AND_ASSIGN(text, mtmarl::ReadFile(err));
  EXPECT_THAT(text, HasSubstr("no index"));
  mtmarl::RemoveAll(dir).IgnoreError();
}

}  // namespace
