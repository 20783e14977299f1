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
#include <arpa/inet.h>
#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <filesystem>
#include <fstream>
#include <functional>
#include <mutex>
#include <regex>
#include <string>
#include <thread>
#include <vector>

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

// An HTTP relay between Chromium and the console that runs `hook` once,
// before it forwards the `nth` request whose path starts with `prefix`. Under
// Chromium's virtual clock a pending request holds the page's time, so the
// change the hook makes lands between two polls of the page, at a known
// point, with no sleeps. One request per connection (it asks the console to
// close).
class HookedRelay {
 public:
  HookedRelay(int backend_port, std::string prefix, int nth,
              std::function<void()> hook)
      : backend_(backend_port),
        prefix_(std::move(prefix)),
        nth_(nth),
        hook_(std::move(hook)) {
    fd_ = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in sa{};
    sa.sin_family = AF_INET;
    sa.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    ::bind(fd_, reinterpret_cast<sockaddr*>(&sa), sizeof(sa));
    ::listen(fd_, 16);
    socklen_t len = sizeof(sa);
    getsockname(fd_, reinterpret_cast<sockaddr*>(&sa), &len);
    port_ = ntohs(sa.sin_port);
    acceptor_ = std::thread([this] {
      while (true) {
        const int c = ::accept(fd_, nullptr, nullptr);
        if (c < 0) return;
        std::lock_guard<std::mutex> lock(mu_);
        conns_.emplace_back([this, c] { Serve(c); });
      }
    });
  }
  ~HookedRelay() {
    ::shutdown(fd_, SHUT_RDWR);
    ::close(fd_);
    acceptor_.join();
    std::lock_guard<std::mutex> lock(mu_);
    for (auto& t : conns_) t.join();
  }
  int port() const { return port_; }
  bool fired() const { return fired_; }

 private:
  void Serve(int c) {
    timeval tv{20, 0};
    setsockopt(c, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
    std::string req;
    char buf[8192];
    size_t end;
    while ((end = req.find("\r\n\r\n")) == std::string::npos) {
      const ssize_t n = ::read(c, buf, sizeof(buf));
      if (n <= 0) return (void)::close(c);
      req.append(buf, n);
    }
    std::smatch m;
    size_t body = 0;
    const std::string head = req.substr(0, end);
    if (std::regex_search(
            head, m,
            std::regex("Content-Length: *([0-9]+)", std::regex::icase)))
      body = std::stoul(m[1]);
    while (req.size() < end + 4 + body) {
      const ssize_t n = ::read(c, buf, sizeof(buf));
      if (n <= 0) break;
      req.append(buf, n);
    }
    const size_t sp = req.find(' ');
    const std::string path = req.substr(sp + 1, req.find(' ', sp + 1) - sp - 1);
    if (path.rfind(prefix_, 0) == 0) {
      std::lock_guard<std::mutex> lock(hook_mu_);
      if (++seen_ == nth_) {
        hook_();
        fired_ = true;
      }
    }
    req = std::regex_replace(
        req, std::regex("\r\nConnection: [^\r]*", std::regex::icase), "");
    req.insert(req.find("\r\n") + 2, "Connection: close\r\n");
    const int b = ::socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in sa{};
    sa.sin_family = AF_INET;
    sa.sin_port = htons(backend_);
    sa.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    if (::connect(b, reinterpret_cast<sockaddr*>(&sa), sizeof(sa)) == 0 &&
        ::write(b, req.data(), req.size()) ==
            static_cast<ssize_t>(req.size())) {
      ssize_t n;
      while ((n = ::read(b, buf, sizeof(buf))) > 0) (void)::write(c, buf, n);
    }
    ::close(b);
    ::close(c);
  }

  int backend_, port_ = 0, fd_ = -1;
  std::string prefix_;
  int nth_, seen_ = 0;
  std::function<void()> hook_;
  std::atomic<bool> fired_{false};
  std::thread acceptor_;
  std::mutex mu_, hook_mu_;
  std::vector<std::thread> conns_;
};

// The sweep page follows a change without a reload: right before the page's
// second poll of /api/sweep, `mtctl cancel live` cancels the live sweep's
// waiting eval; the DOM Chromium dumps at the end shows it CANCELLED, drawn
// by the same page load (app.js counts its draws in data-loaded).
TEST_F(ConsoleBrowserTest, SweepPageFollowsTheSweepWithoutReloading) {
  const int console_port = std::stoi(url_.substr(url_.rfind(':') + 1));
  int cancel_rc = -1;
  HookedRelay relay(console_port, "/api/sweep?", 2, [&] {
    cancel_rc = Ctl(home_ + "/ctl", {"--coordinator", address_, "--token-file",
                                     token_file_, "cancel", "live"})
                    .exit_code;
  });
  url_ = "http://127.0.0.1:" + std::to_string(relay.port()) + "/";
  const std::string dom = Dom("/sweep?id=live");
  ASSERT_TRUE(relay.fired()) << "the page polled /api/sweep only once";
  EXPECT_EQ(cancel_rc, 0);
  EXPECT_THAT(dom, HasSubstr("id=\"grid\""));
  EXPECT_THAT(dom, HasSubstr("data-state=\"CANCELLED\"")) << dom;
  std::smatch loaded;
  ASSERT_TRUE(
      std::regex_search(dom, loaded, std::regex("data-loaded=\"([0-9]+)\"")));
  // The first draw (before the cancel) and at least the poll after it.
  EXPECT_GE(std::stoi(loaded[1]), 2);
}

}  // namespace
}  // namespace mtmarl::e2e
