// mtctl up, down and artifacts get (commands.h).
#include <cstdlib>
#include <ostream>

#include "absl/strings/match.h"
#include "absl/strings/str_join.h"
#include "client/ctl/commands/commands.h"
#include "client/ctl/local_cluster.h"
#include "common/status_macros.h"
#include "nlohmann/json.hpp"
#include "rpc/artifacts.h"
#include "rpc/resolve.h"

namespace mtmarl::ctl {
namespace {

using json = nlohmann::json;

// Whether a coordinator serves at `address` (waiting up to 1 s for it).
absl::Status Probe(const std::string& address) {
  rpc::Config config;
  config.address = address;
  config.deadline_s = 1;
  ASSIGN_OR_RETURN(auto client, rpc::Client::Create(config));
  auto ctx = client->Context();
  ctx->set_wait_for_ready(true);
  v1::GetServerInfoRequest req;
  v1::ServerInfo info;
  const grpc::Status st =
      client->coordinator().GetServerInfo(ctx.get(), req, &info);
  // A coordinator that demands a token is up: later calls need the token.
  if (st.error_code() == grpc::StatusCode::UNAUTHENTICATED ||
      st.error_code() == grpc::StatusCode::PERMISSION_DENIED) {
    return absl::OkStatus();
  }
  return client->Convert(st, "probe");
}

}  // namespace

std::string DefaultDataDir(const Globals& globals) {
  if (!globals.data_dir.empty()) return globals.data_dir;
  const char* env = std::getenv("MTCTL_DATA_DIR");
  if (env != nullptr && *env) return env;
  const std::string last = rpc::LastClusterDir();
  if (!last.empty()) return last;
  const char* home = std::getenv("HOME");
  return std::string(home != nullptr ? home : "/tmp") + "/.mtmarl/local";
}

absl::Status CmdUp(Session& session, const UpOptions& o) {
  LocalClusterConfig config;
  config.data_dir =
      o.data_dir.empty() ? DefaultDataDir(session.globals()) : o.data_dir;
  config.cpu_workers = o.cpu_workers;
  config.gpu_workers = o.gpu_workers;
  config.bin_dir = o.bin_dir;
  config.coordinator_args = o.coordinator_args;
  config.worker_args = o.worker_args;
  ASSIGN_OR_RETURN(const ClusterInfo info, StartLocalCluster(config, Probe));
  rpc::RememberLastCluster(config.data_dir);
  if (session.Json()) {
    json j = {{"address", info.address},
              {"console", info.console_url},
              {"data_dir", info.data_dir},
              {"already_running", info.already_running},
              {"restarted", info.restarted}};
    for (const auto& p : info.processes) {
      j["processes"].push_back(
          {{"name", p.name}, {"pid", p.pid}, {"log", p.log}});
    }
    session.out() << j.dump(2) << "\n";
    return absl::OkStatus();
  }
  session.err() << (info.already_running ? "local cluster already running at "
                                         : "local cluster up at ")
                << info.address << " (data dir " << info.data_dir << ")\n";
  if (!info.console_url.empty()) {
    session.err() << "web console at " << info.console_url << "\n";
  }
  if (!info.restarted.empty()) {
    session.err() << "restarted the worker(s) that had died: "
                  << absl::StrJoin(info.restarted, ", ") << "\n";
  }
  Table t;
  t.columns = {"process", "pid", "log"};
  for (const auto& p : info.processes) t.AddRow({p.name, p.pid, p.log});
  session.Print(t);
  return absl::OkStatus();
}

absl::Status CmdDown(Session& session, const DownOptions& o) {
  const std::string data_dir =
      o.data_dir.empty() ? DefaultDataDir(session.globals()) : o.data_dir;
  auto info = ReadLocalCluster(data_dir);
  if (!info.ok()) {
    if (absl::IsNotFound(info.status())) {
      session.err() << "no local cluster running in " << data_dir << "\n";
      rpc::ForgetLastCluster(data_dir);
      return absl::OkStatus();
    }
    return info.status();
  }
  std::vector<int> by_hand;
  RETURN_IF_ERROR(StopLocalCluster(data_dir, o.grace_s, &by_hand));
  rpc::ForgetLastCluster(data_dir);
  session.err() << "stopped " << info->processes.size()
                << " process(es) of the local cluster in " << data_dir
                << " (logs and data kept)";
  if (!by_hand.empty()) {
    session.err() << " and " << by_hand.size()
                  << " worker(s) started by hand against it (pid "
                  << absl::StrJoin(by_hand, ", ") << ")";
  }
  session.err() << "\n";
  return absl::OkStatus();
}

absl::StatusOr<std::string> ArtifactDigestOf(const std::string& id,
                                             std::string* checkpoint_job) {
  checkpoint_job->clear();
  if (absl::StartsWith(id, "sha256:")) return id;
  if (absl::StartsWith(id, "ckpt-")) {
    // A checkpoint id: "ckpt-<job>-<step>"; its digest is looked up via the
    // job's checkpoints.
    const std::string rest = id.substr(5);
    *checkpoint_job = rest.substr(0, rest.rfind('-'));
    return std::string();
  }
  if (id.size() == 64) return "sha256:" + id;
  return absl::InvalidArgumentError(
      "artifact id '" + id + "': expected sha256:<64 hex> or a checkpoint id");
}

absl::Status CmdArtifactGet(Session& session, const std::string& id,
                            const std::string& out_path) {
  RETURN_IF_ERROR(session.Connect());
  std::string job;
  ASSIGN_OR_RETURN(std::string digest, ArtifactDigestOf(id, &job));
  if (!job.empty()) {
    v1::ListCheckpointsRequest req;
    req.set_job_id(job);
    v1::ListCheckpointsResponse resp;
    RETURN_IF_ERROR(session.Call(&v1::Coordinator::Stub::ListCheckpoints, req,
                                 &resp, "checkpoint " + id));
    for (const auto& c : resp.checkpoints()) {
      if (c.id() == id) digest = c.artifact().digest();
    }
    if (digest.empty()) return absl::NotFoundError("no checkpoint " + id);
  }
  RETURN_IF_ERROR(rpc::DownloadFile(session.client(), digest, out_path));
  session.err() << "wrote " << out_path << " (" << digest << ")\n";
  return absl::OkStatus();
}

}  // namespace mtmarl::ctl
