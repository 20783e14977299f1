#include "client/ctl/commands/session.h"

#include <chrono>
#include <cmath>
#include <ostream>

#include "absl/strings/ascii.h"
#include "absl/strings/str_join.h"
#include "common/status_macros.h"
#include "fmt/format.h"
#include "google/protobuf/util/json_util.h"
#include "nlohmann/json.hpp"
#include "rpc/resolve.h"

namespace mtmarl::ctl {

using json = nlohmann::json;

int ExitCodeFor(const absl::Status& status) {
  if (status.ok()) return 0;
  return rpc::IsConnectionError(status) ? 2 : 1;
}

Session::Session(Globals globals, std::ostream& out, std::ostream& err,
                 bool out_is_tty, bool err_is_tty)
    : globals_(std::move(globals)),
      out_(out),
      err_(err),
      out_is_tty_(out_is_tty),
      err_is_tty_(err_is_tty) {}

absl::Status Session::Connect() {
  if (client_) return absl::OkStatus();
  auto address =
      rpc::ResolveCoordinatorAddress(globals_.coordinator, globals_.data_dir);
  if (!address.ok()) {
    return rpc::MakeConnectionError(
        absl::UnavailableError(address.status().message()));
  }
  auto token = rpc::ResolveToken(globals_.token_file);
  if (!token.ok()) return token.status();
  rpc::Config config;
  config.address = *address;
  config.token = *token;
  config.tls_ca_file = globals_.tls_ca;
  config.deadline_s = globals_.timeout_s;
  auto client = rpc::Client::Create(config);
  if (!client.ok()) return client.status();
  client_ = *client;
  return absl::OkStatus();
}

void Session::Print(const Table& table) {
  RenderOptions options;
  options.precision = globals_.precision;
  // --format is checked by the CLI; an unknown one prints a table.
  const Format format = ParseFormat(globals_.format).value_or(Format::kTable);
  out_ << Render(table, format, options) << std::flush;
}

bool Session::Json() const {
  return absl::AsciiStrToLower(globals_.format) == "json";
}

bool Session::TableFormat() const {
  return absl::AsciiStrToLower(globals_.format) == "table";
}

std::string StateName(v1::JobState state) { return v1::JobState_Name(state); }

std::string KindName(v1::JobKind kind) {
  return absl::AsciiStrToLower(v1::JobKind_Name(kind));
}

bool IsTerminal(v1::JobState s) {
  return s == v1::SUCCEEDED || s == v1::FAILED || s == v1::CANCELLED ||
         s == v1::UPSTREAM_FAILED;
}

std::string ProtoJson(const google::protobuf::Message& message) {
  std::string out;
  google::protobuf::util::JsonPrintOptions o;
  o.add_whitespace = true;
  o.preserve_proto_field_names = true;
  o.always_print_primitive_fields = true;
  (void)google::protobuf::util::MessageToJsonString(message, &out, o);
  return out;
}

std::string AxesText(const std::string& axes_json) {
  if (axes_json.empty()) return "";
  try {
    const json j = json::parse(axes_json);
    std::vector<std::string> parts;
    for (auto it = j.begin(); it != j.end(); ++it) {
      parts.push_back(it.key() + "=" +
                      (it.value().is_string() ? it.value().get<std::string>()
                                              : it.value().dump()));
    }
    return absl::StrJoin(parts, " ");
  } catch (const std::exception&) {
    return axes_json;
  }
}

std::string FormatDuration(double s) {
  if (!std::isfinite(s) || s < 0) return "?";
  const int64_t t = static_cast<int64_t>(s + 0.5);
  if (t >= 3600) return fmt::format("{}h{:02d}m", t / 3600, (t % 3600) / 60);
  if (t >= 60) return fmt::format("{}m{:02d}s", t / 60, t % 60);
  return fmt::format("{}s", t);
}

std::string Bar(double fraction, int width) {
  fraction = std::max(0.0, std::min(1.0, fraction));
  const int full = static_cast<int>(fraction * width + 0.5);
  return "[" + std::string(full, '#') + std::string(width - full, '.') + "]";
}

bool LooksLikeJobId(const std::string& id) {
  return id.size() > 2 &&
         (id[0] == 'c' || id[0] == 't' || id[0] == 'e' || id[0] == 'i') &&
         id[1] == '-';
}

int64_t NowMs() {
  return std::chrono::duration_cast<std::chrono::milliseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

absl::StatusOr<std::vector<v1::Job>> AllJobs(
    Session& session, const std::string& sweep,
    const std::vector<v1::JobState>& states,
    const std::vector<v1::JobKind>& kinds) {
  std::vector<v1::Job> out;
  v1::ListJobsRequest req;
  req.set_sweep(sweep);
  for (auto s : states) req.add_states(s);
  for (auto k : kinds) req.add_kinds(k);
  req.set_page_size(1000);
  while (true) {
    v1::ListJobsResponse resp;
    RETURN_IF_ERROR(session.Call(&v1::Coordinator::Stub::ListJobs, req, &resp,
                                 "listing jobs"));
    for (const auto& j : resp.jobs()) out.push_back(j);
    if (resp.next_page_token().empty()) break;
    req.set_page_token(resp.next_page_token());
  }
  return out;
}

}  // namespace mtmarl::ctl
