// File: client/ctl/commands/session.h
//
// What every mtctl command runs with: the global options, the output
// streams (data to `out`, progress and notes to `err`), and a connection to
// the coordinator opened on the first call (rpc/). Also the small helpers the
// commands share (job state names, durations, paging through ListJobs) and
// the exit-code rule. The commands themselves are declared in commands.h.
//
// A Session is used by one thread (the CLI's); not thread-safe.
#ifndef MTMARL_CLIENT_CTL_COMMANDS_SESSION_H_
#define MTMARL_CLIENT_CTL_COMMANDS_SESSION_H_

#include <iosfwd>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "client/results/output.h"
#include "google/protobuf/message.h"
#include "mtmarl/v1/coordinator.grpc.pb.h"
#include "rpc/client.h"

namespace mtmarl::ctl {

// The global options (docs/cli.md "Global options").
struct Globals {
  std::string coordinator;       // --coordinator / $MTCTL_COORDINATOR
  std::string data_dir;          // --data-dir / $MTCTL_DATA_DIR
  std::string token_file;        // --token-file / $MTCTL_TOKEN_FILE
  std::string tls_ca;            // --tls-ca
  std::string format = "table";  // --format: table, json or csv
  double timeout_s = rpc::kDefaultDeadlineS;  // --timeout
  int precision = 3;                          // --precision
};

// 0 for OK; 2 when the coordinator is unreachable or rejected the
// credentials (rpc::IsConnectionError); 1 for every other error.
int ExitCodeFor(const absl::Status& status);

class Session {
 public:
  // `out` gets the data, `err` the progress and notes; both must outlive
  // the session. `*_tty` say whether they are terminals (progress redraws
  // in place, `status --watch` clears the screen).
  Session(Globals globals, std::ostream& out, std::ostream& err,
          bool out_is_tty = false, bool err_is_tty = false);

  const Globals& globals() const { return globals_; }
  Globals& mutable_globals() { return globals_; }
  std::ostream& out() { return out_; }
  std::ostream& err() { return err_; }
  bool out_is_tty() const { return out_is_tty_; }
  bool err_is_tty() const { return err_is_tty_; }

  // Resolves the address and token (rpc/resolve.h) and creates the client
  // once. A missing address is a connection error (exit code 2).
  absl::Status Connect();
  // The client; Connect() must have succeeded.
  rpc::Client& client() { return *client_; }

  // One Coordinator call, connecting first; `timeout_s` <= 0: --timeout.
  template <typename Req, typename Resp>
  absl::Status Call(grpc::Status (v1::Coordinator::Stub::*method)(
                        grpc::ClientContext*, const Req&, Resp*),
                    const Req& request, Resp* response, const std::string& what,
                    double timeout_s = 0) {
    absl::Status connected = Connect();
    if (!connected.ok()) return connected;
    return client_->Call(method, request, response, what, timeout_s);
  }

  // Writes `table` to out() in --format with --precision.
  void Print(const Table& table);
  // --format json.
  bool Json() const;
  // --format table.
  bool TableFormat() const;

 private:
  Globals globals_;
  std::ostream& out_;
  std::ostream& err_;
  bool out_is_tty_, err_is_tty_;
  std::shared_ptr<rpc::Client> client_;
};

// ---------------------------------------------------------------- helpers

std::string StateName(v1::JobState state);
// "collect", "train", "eval", "import".
std::string KindName(v1::JobKind kind);
// SUCCEEDED, FAILED, CANCELLED, UPSTREAM_FAILED.
bool IsTerminal(v1::JobState state);
// A message as indented JSON with proto field names and default values.
std::string ProtoJson(const google::protobuf::Message& message);
// {"algorithm":"bc","seed":0} -> "algorithm=bc seed=0" (input kept when it
// is not JSON).
std::string AxesText(const std::string& axes_json);
// 42 -> "42s", 75 -> "1m15s", 3700 -> "1h01m"; "?" for negative / NaN.
std::string FormatDuration(double seconds);
// "[####......]" of `width` cells for a fraction in [0, 1].
std::string Bar(double fraction, int width);
// "c-…", "i-…", "t-…", "e-…": a job id rather than a sweep id or name.
bool LooksLikeJobId(const std::string& id);
// Milliseconds since the epoch.
int64_t NowMs();

// Every job of `sweep` (empty: all), filtered by state and kind, following
// ListJobs' pages.
absl::StatusOr<std::vector<v1::Job>> AllJobs(
    Session& session, const std::string& sweep,
    const std::vector<v1::JobState>& states = {},
    const std::vector<v1::JobKind>& kinds = {});

}  // namespace mtmarl::ctl

#endif  // MTMARL_CLIENT_CTL_COMMANDS_SESSION_H_
