// mtctl submit's part of `dataset.import` (commands.h, PrepareImports): the
// dataset directories a sweep file names are checked, packed with the
// worker's deterministic tar (common/dir_archive.h), uploaded, and their
// paths replaced by the digests in the text that is sent.
#include <sys/stat.h>

#include <set>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "client/ctl/commands/commands.h"
#include "common/dir_archive.h"
#include "common/file_util.h"
#include "common/sha256.h"
#include "common/status_macros.h"
#include "nlohmann/json.hpp"
#include "rpc/artifacts.h"
#include "server/sweep/sweep.h"

namespace mtmarl::ctl {
namespace {

using json = nlohmann::json;

bool IsDirectory(const std::string& path) {
  struct stat st;
  return ::stat(path.c_str(), &st) == 0 && S_ISDIR(st.st_mode);
}

// "file:line:col: dataset.import[.task]" for messages.
std::string Where(const std::string& file, const sweep::DatasetImportRef& r) {
  return absl::StrCat(file, ":", r.line, ":", r.column, ": dataset.import",
                      r.task.empty() ? "" : "." + r.task);
}

}  // namespace

std::string ResolveImportPath(const std::string& path,
                              const std::string& sweep_file) {
  if (path.empty() || path[0] == '/') return path;
  const auto slash = sweep_file.rfind('/');
  if (slash == std::string::npos) return path;
  return sweep_file.substr(0, slash + 1) + path;
}

absl::StatusOr<std::string> CheckImportDir(const std::string& dir,
                                           const std::string& env,
                                           const std::string& task,
                                           const std::string& where) {
  if (!IsDirectory(dir)) {
    return absl::NotFoundError(
        absl::StrCat(where, ": '", dir, "' is not a dataset directory"));
  }
  auto text = ReadFile(dir + "/manifest.json");
  if (!text.ok()) {
    return absl::FailedPreconditionError(
        absl::StrCat(where, ": '", dir,
                     "' has no manifest.json (a dataset directory of mtdata "
                     "collect or mtdata import-vault)"));
  }
  const json m = json::parse(*text, nullptr, false);
  if (!m.is_object() || !m.value("task", json()).is_string() ||
      !m.value("family", json()).is_string()) {
    return absl::FailedPreconditionError(
        absl::StrCat(where, ": ", dir,
                     "/manifest.json is not a dataset manifest (no task and "
                     "family)"));
  }
  const std::string family = m["family"].get<std::string>();
  const std::string m_task = m["task"].get<std::string>();
  if (family != env) {
    return absl::FailedPreconditionError(absl::StrCat(
        where, ": '", dir, "' holds a dataset of env '", family, "' (task ",
        m_task, "), but the sweep's env is '", env, "'"));
  }
  if (!task.empty() && m_task != task) {
    return absl::FailedPreconditionError(
        absl::StrCat(where, ": '", dir, "' holds a dataset of task ", m_task,
                     ", not of ", task));
  }
  return m_task;
}

absl::StatusOr<std::vector<ImportedDataset>> PrepareImports(
    Session& session, const std::string& file, bool dry_run,
    std::string* text) {
  ASSIGN_OR_RETURN(const std::vector<sweep::DatasetImportRef> refs,
                   sweep::FindDatasetImports(*text, file));
  std::vector<ImportedDataset> out;
  std::vector<std::pair<sweep::DatasetImportRef, std::string>> replaced;
  std::string tmp;
  for (const sweep::DatasetImportRef& r : refs) {
    ImportedDataset d;
    d.task = r.task;
    if (!r.is_path) {
      d.digest = r.ref;
      out.push_back(std::move(d));
      continue;
    }
    d.source = ResolveImportPath(r.ref, file);
    const std::string where = Where(file, r);
    ASSIGN_OR_RETURN(d.manifest_task,
                     CheckImportDir(d.source, r.env, r.task, where));
    if (tmp.empty()) {
      ASSIGN_OR_RETURN(tmp, MakeTempDir("mtctl-import"));
    }
    // One tar at a time: a dataset can be large.
    const std::string tar = tmp + "/dataset.tar";
    absl::Status packed = PackDir(d.source, tar);
    absl::StatusOr<std::string> digest =
        packed.ok() ? FileArtifactDigest(tar, &d.size_bytes)
                    : absl::StatusOr<std::string>(packed);
    if (digest.ok() && !dry_run) {
      absl::Status connected = session.Connect();
      digest = connected.ok()
                   ? rpc::UploadFile(session.client(), tar, "dataset")
                   : absl::StatusOr<std::string>(connected);
      d.uploaded = digest.ok();
    }
    (void)::unlink(tar.c_str());
    if (!digest.ok()) {
      (void)RemoveAll(tmp);
      return absl::Status(
          digest.status().code(),
          absl::StrCat(where, ": ", d.source, ": ", digest.status().message()));
    }
    d.digest = *digest;
    replaced.emplace_back(r, d.digest);
    out.push_back(std::move(d));
  }
  if (!tmp.empty()) (void)RemoveAll(tmp);
  *text = sweep::ReplaceDatasetImports(*std::move(text), std::move(replaced));
  return out;
}

absl::Status MatchImportsToCells(const std::string& text,
                                 const std::string& file,
                                 std::vector<ImportedDataset>* imports) {
  auto catalog = sweep::RegistryTaskCatalog();
  if (!catalog.ok()) return absl::OkStatus();
  // A sweep the coordinator will refuse: it says why, with every problem.
  auto expanded = sweep::ParseAndExpandSweep(text, file, **catalog);
  if (!expanded.ok()) return absl::OkStatus();
  std::vector<ImportedDataset> rows;
  std::set<std::string> seen;
  for (const sweep::ExpandedJob& j : expanded->jobs) {
    if (j.kind != sweep::JobKind::kImport) continue;
    const std::string task = j.payload.value("task", "");
    const std::string digest = j.payload.value("artifact", "");
    for (const ImportedDataset& d : *imports) {
      if (d.digest != digest || !(d.task.empty() || d.task == task)) continue;
      // The scalar form names no task in the file: its dataset must be of
      // the task each cell trains on.
      if (!d.manifest_task.empty() && d.manifest_task != task) {
        return absl::FailedPreconditionError(absl::StrCat(
            file, ": dataset.import: '", d.source, "' holds a dataset of task ",
            d.manifest_task, ", but a cell trains on ", task, " with it"));
      }
      if (!seen.insert(task + " " + digest).second) continue;
      ImportedDataset row = d;
      row.task = task;
      rows.push_back(std::move(row));
    }
  }
  *imports = std::move(rows);
  return absl::OkStatus();
}

Table ImportsTable(const std::vector<ImportedDataset>& imports) {
  Table t;
  t.columns = {"imported dataset", "digest", "size", "source"};
  for (const ImportedDataset& d : imports) {
    t.AddRow(
        {d.task, d.digest, d.source.empty() ? json("-") : json(d.size_bytes),
         d.source.empty() ? std::string("(digest in the file)") : d.source});
  }
  return t;
}

}  // namespace mtmarl::ctl
