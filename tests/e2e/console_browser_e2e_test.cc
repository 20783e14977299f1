// The web console in a real browser: an index filled through the Store (a
// finished sweep "done" and a running one "live", server/console/
// console_fixture.h), a real mtcoord with a token serving it on
// --http-listen, and Debian's headless Chromium loading each page. Chromium
// signs in the way a person does (a form POSTs the token to /login, the
// cookie follows), runs app.js, and the test reads the DOM it dumps: the
// sweeps' states, the grid's cells, the job's attempts and log, the curves'
// groups, and the results' numbers, which must equal `mtctl results --format
// json`. Screenshots at 1280 px and 390 px go to
// $MTMARL_BINARY_DIR/test-artifacts/console/. Requests without the token are
// refused. Skips (and says so) only when chromium is not installed.
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <regex>
#include <string>

#include "common/file_util.h"
#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "server/console/console_fixture.h"
#include "tests/e2e/e2e_util.h"

namespace mtmarl::e2e {
namespace {

using ::testing::HasSubstr;
using json = nlohmann::json;

constexpr char kToken[] = "console-e2e-token-0123456789";

std::string Chromium() {
  if (const char* c = std::getenv("MTMARL_CHROMIUM")) return c;
  return "/usr/bin/chromium";
}

std::string Slurp(const std::string& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

class ConsoleBrowserTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if (::access(Chromium().c_str(), X_OK) != 0)
      GTEST_SKIP() << Chromium()
                   << " is not installed: the browser test needs Debian's "
                      "chromium (apt-get install chromium; "
                      "deploy/install-deps.sh)";
    home_ = MakeIsolatedHome("console_e2e");
    ASSERT_FALSE(home_.empty());
    data_ = home_ + "/coord";
    ASSERT_OK(MakeDirs(data_));
    {
      ASSERT_OK_AND_ASSIGN(auto store,
                           console::OpenDemoStore(data_ + "/index.db"));
      ASSERT_OK_AND_ASSIGN(ids_, console::PopulateDemo(store.get()));
    }
    token_file_ = home_ + "/token";
    const std::string& token_file = token_file_;
    std::ofstream(token_file) << kToken << "\n";
    ::chmod(token_file.c_str(), 0600);
    const std::string out = home_ + "/mtcoord.out";
    pid_ = fork();
    if (pid_ == 0) {
      freopen(out.c_str(), "w", stdout);
      freopen((home_ + "/mtcoord.err").c_str(), "w", stderr);
      const std::string bin = Bin("mtcoord");
      execl(bin.c_str(), bin.c_str(), "--data-dir", data_.c_str(), "--listen",
            "127.0.0.1:0", "--http-listen", "127.0.0.1:0", "--token-file",
            token_file.c_str(), static_cast<char*>(nullptr));
      _exit(127);
    }
    ASSERT_TRUE(WaitFor(
        [&] {
          std::smatch m;
          const std::string text = Slurp(out);
          static const std::regex kUrl("mtcoord console on (http://[^ \n]+)");
          static const std::regex kAddr("mtcoord listening on ([^ \n]+)");
          if (!std::regex_search(text, m, kUrl)) return false;
          url_ = m[1];
          if (std::regex_search(text, m, kAddr)) address_ = m[1];
          return true;
        },
        30))
        << Slurp(home_ + "/mtcoord.err");
    artifacts_ = std::string(std::getenv("MTMARL_BINARY_DIR")
                                 ? std::getenv("MTMARL_BINARY_DIR")
                                 : home_.c_str()) +
                 "/test-artifacts/console";
    std::filesystem::create_directories(artifacts_);
  }
  void TearDown() override {
    if (pid_ > 0) {
      kill(pid_, SIGTERM);
      int status = 0;
      waitpid(pid_, &status, 0);
    }
    if (!home_.empty()) RemoveAll(home_).IgnoreError();
  }

  // A local page that signs in as a person would: it POSTs the token to
  // /login with next=`path`, and the browser follows the redirect with the
  // session cookie.
  std::string SignInPage(const std::string& path) {
    static int n = 0;
    const std::string file = home_ + "/signin-" + std::to_string(n++) + ".html";
    std::string next;
    for (char c : path) {
      if (isalnum(static_cast<unsigned char>(c)) || c == '/' || c == '-' ||
          c == '_')
        next.push_back(c);
      else
        next += "%" + absl_hex(c);
    }
    std::ofstream(file) << "<!doctype html><form id=f method=post action=\""
                        << url_ << "login?next=" << next
                        << "\"><input name=token value=\"" << kToken
                        << "\"></form><script>document.getElementById('f')"
                           ".submit()</script>";
    return "file://" + file;
  }
  static std::string absl_hex(char c) {
    char buf[4];
    snprintf(buf, sizeof(buf), "%02X", static_cast<unsigned char>(c));
    return buf;
  }
  std::vector<std::string> ChromiumArgs(const std::string& width) {
    return {Chromium(),
            "--headless",
            "--disable-gpu",
            "--no-sandbox",
            "--no-first-run",
            "--user-data-dir=" + home_ + "/chromium",
            "--allow-file-access-from-files",
            "--window-size=" + width + ",900",
            "--virtual-time-budget=8000"};
  }
  // The DOM of `path` after app.js ran (signed in).
  std::string Dom(const std::string& path) {
    auto args = ChromiumArgs("1280");
    args.push_back("--dump-dom");
    args.push_back(SignInPage(path));
    RunResult r = RunProgram(args, 90);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    return r.out;
  }
  void Screenshot(const std::string& path, const std::string& name,
                  const std::string& width) {
    const std::string png = artifacts_ + "/" + name + "-" + width + ".png";
    std::filesystem::remove(png);
    auto args = ChromiumArgs(width);
    args.push_back("--screenshot=" + png);
    args.push_back(SignInPage(path));
    RunResult r = RunProgram(args, 90);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    EXPECT_TRUE(std::filesystem::exists(png)) << png << "\n" << r.err;
    if (std::filesystem::exists(png)) {
      EXPECT_GT(std::filesystem::file_size(png), 5000u) << png;
    }
  }

  std::string home_, data_, url_, address_, artifacts_, token_file_;
  console::DemoJobs ids_;
  pid_t pid_ = -1;
};

TEST_F(ConsoleBrowserTest, PagesShowTheStoreAndRefuseWithoutTheToken) {
  // Without the token: the browser lands on the sign-in form, and the JSON
  // endpoints answer 401 (curl-free: chromium's own fetch of the raw URL).
  {
    auto args = ChromiumArgs("1280");
    args.push_back("--dump-dom");
    args.push_back(url_ + "sweep?id=live");
    RunResult r = RunProgram(args, 90);
    EXPECT_THAT(r.out, HasSubstr("type=\"password\""));
    EXPECT_EQ(r.out.find(ids_.live_failed_train), std::string::npos);
    args.back() = url_ + "api/sweeps";
    r = RunProgram(args, 90);
    EXPECT_THAT(r.out, HasSubstr("needs the coordinator"));
    EXPECT_EQ(r.out.find("\"live\""), std::string::npos);
  }

  const std::string sweeps = Dom("/");
  EXPECT_THAT(sweeps, HasSubstr("data-sweep=\"done\""));
  EXPECT_THAT(sweeps, HasSubstr("data-sweep=\"live\""));
  EXPECT_THAT(sweeps, HasSubstr("data-status=\"succeeded\""));
  EXPECT_THAT(sweeps, HasSubstr("RUNNING 1"));
  EXPECT_THAT(sweeps, HasSubstr("FAILED 1"));
  // The page polled its JSON again without a reload (each draw counts).
  std::smatch loaded;
  ASSERT_TRUE(std::regex_search(sweeps, loaded,
                                std::regex("data-loaded=\"([0-9]+)\"")));
  EXPECT_GE(std::stoi(loaded[1]), 2) << "no poll within the virtual 8 s";

  const std::string live = Dom("/sweep?id=live");
  std::smatch m;
  EXPECT_TRUE(
      std::regex_search(live, m,
                        std::regex("id=\"job-" + ids_.live_running_train +
                                   "\"[^>]*data-state=\"RUNNING\"")))
      << live;
  EXPECT_TRUE(
      std::regex_search(live, m,
                        std::regex("id=\"job-" + ids_.live_failed_train +
                                   "\"[^>]*data-state=\"FAILED\"")));
  EXPECT_THAT(live, HasSubstr("data-state=\"UPSTREAM_FAILED\""));
  EXPECT_THAT(live, HasSubstr("data-job=\"" + ids_.live_failed_train + "\""));
  EXPECT_THAT(live, HasSubstr("boom"));  // the failed job's last log line

  const std::string job = Dom("/job?id=" + ids_.done_train);
  EXPECT_THAT(job, HasSubstr("w-gpu"));
  EXPECT_THAT(job, HasSubstr("train: done"));  // the log tail
  EXPECT_THAT(job, HasSubstr("ckpt-"));        // checkpoints listed

  const std::string curves = Dom("/curves?id=live&by=algorithm");
  EXPECT_THAT(curves, HasSubstr("class=\"uplot"));
  // Both trains (seeds 0 and 1) are one group; its last mean is over the
  // seeds that reached the last step: only seed 0 (2.0/3 at step 20).
  EXPECT_THAT(curves, HasSubstr("data-group=\"oryx\""));
  EXPECT_THAT(curves, HasSubstr("<td>2</td>"));  // two seeds in the group
  EXPECT_THAT(curves, HasSubstr("0.667"));

  // Results: the numbers mtctl results prints.
  RunResult up;
  json want = CtlJson(home_ + "/ctl",
                      {"--coordinator", address_, "--token-file", token_file_,
                       "results", "--sweep", "done"},
                      &up);
  ASSERT_FALSE(want.is_null()) << up.out << up.err;
  const std::string results =
      Dom("/results?id=done&prow=algorithm&pcol=algorithm");
  EXPECT_THAT(results, HasSubstr("<td data-key=\"algorithm\">oryx</td>"));
  EXPECT_THAT(results, HasSubstr("id=\"pivot\""));
  std::vector<double> shown;
  static const std::regex kMean("data-mean=\"([-0-9.e]+)\"");
  for (auto it = std::sregex_iterator(results.begin(), results.end(), kMean);
       it != std::sregex_iterator(); ++it)
    shown.push_back(std::stod((*it)[1]));
  std::vector<double> expected;
  for (const json& row : want) expected.push_back(row["mean"].get<double>());
  ASSERT_FALSE(expected.empty()) << want.dump();
  ASSERT_EQ(shown.size(), expected.size()) << results;
  for (size_t i = 0; i < shown.size(); ++i)
    EXPECT_NEAR(shown[i], expected[i], 1e-9);

  for (const std::string width : {"1280", "390"}) {
    Screenshot("/", "sweeps", width);
    Screenshot("/sweep?id=live", "sweep", width);
    Screenshot("/job?id=" + ids_.live_failed_train, "job", width);
    Screenshot("/curves?id=done", "curves", width);
    Screenshot("/results?id=done", "results", width);
  }
}

}  // namespace
}  // namespace mtmarl::e2e
