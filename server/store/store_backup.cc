// File: server/store/store_backup.cc
//
// Store's operations on the database file as a whole: the integrity check
// and online backups (through the live writer, or through a connection of
// its own for a database another process serves).

#include <sqlite3.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <mutex>
#include <string>
#include <thread>

#include "absl/strings/str_cat.h"
#include "common/status_macros.h"
#include "server/store/store.h"

namespace mtmarl::store {

absl::Status Store::QuickCheck() {
  std::lock_guard<std::mutex> lock(mu_);
  ASSIGN_OR_RETURN(Stmt s, writer_->Prepare("PRAGMA quick_check"));
  ASSIGN_OR_RETURN(bool row, s.Step());
  std::string r = row ? s.Text(0) : "";
  if (r != "ok") {
    return absl::DataLossError(
        absl::StrCat("PRAGMA quick_check on ", config_.db_path, " reports: ", r,
                     "; restore a backup (mtcoord backup) or salvage "
                     "with `sqlite3 FILE .recover`"));
  }
  return absl::OkStatus();
}

absl::Status Store::Backup(const std::string& out_path) {
  sqlite3* dest = nullptr;
  int rc = sqlite3_open_v2(out_path.c_str(), &dest,
                           SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE, nullptr);
  if (rc != SQLITE_OK) {
    absl::Status s =
        SqliteError(dest, rc, absl::StrCat("opening backup target ", out_path));
    sqlite3_close_v2(dest);
    return s;
  }
  absl::Status result;
  {
    // The backup reads through the writer connection, step by step, so the
    // writer lock is released between steps and RPCs keep flowing.
    std::unique_lock<std::mutex> lock(mu_);
    sqlite3_backup* b =
        sqlite3_backup_init(dest, "main", writer_->raw(), "main");
    if (!b) {
      result = SqliteError(dest, sqlite3_errcode(dest), "backup init");
    } else {
      while (true) {
        rc = sqlite3_backup_step(b, 256);
        if (rc == SQLITE_DONE) break;
        if (rc != SQLITE_OK && rc != SQLITE_BUSY && rc != SQLITE_LOCKED) {
          result = SqliteError(dest, rc, "backup step");
          break;
        }
        lock.unlock();
        std::this_thread::yield();
        lock.lock();
      }
      sqlite3_backup_finish(b);
    }
  }
  sqlite3_close_v2(dest);
  return result;
}

absl::Status BackupDatabaseFile(const std::string& db_path,
                                const std::string& out_path) {
  if (access(db_path.c_str(), R_OK) != 0) {
    return absl::NotFoundError(absl::StrCat("no index at ", db_path));
  }
  if (access(out_path.c_str(), F_OK) == 0) {
    return absl::AlreadyExistsError(
        absl::StrCat(out_path, " exists; choose a new file"));
  }
  sqlite3* from = nullptr;
  sqlite3* to = nullptr;
  const std::string tmp = out_path + ".partial";
  auto fail = [&](const std::string& what, sqlite3* db) {
    std::string msg = absl::StrCat(what, ": ", db ? sqlite3_errmsg(db) : "?");
    if (from) sqlite3_close_v2(from);
    if (to) sqlite3_close_v2(to);
    unlink(tmp.c_str());
    return absl::InternalError(msg);
  };
  if (sqlite3_open_v2(db_path.c_str(), &from, SQLITE_OPEN_READONLY, nullptr) !=
      SQLITE_OK) {
    return fail("opening " + db_path, from);
  }
  sqlite3_busy_timeout(from, 5000);
  unlink(tmp.c_str());
  if (sqlite3_open_v2(tmp.c_str(), &to,
                      SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE,
                      nullptr) != SQLITE_OK) {
    return fail("creating " + tmp, to);
  }
  sqlite3_backup* b = sqlite3_backup_init(to, "main", from, "main");
  if (!b) return fail("backup init", to);
  int rc;
  while ((rc = sqlite3_backup_step(b, 512)) == SQLITE_OK || rc == SQLITE_BUSY ||
         rc == SQLITE_LOCKED) {
    if (rc != SQLITE_OK) sqlite3_sleep(10);
  }
  sqlite3_backup_finish(b);
  if (rc != SQLITE_DONE) return fail("backup step", to);
  sqlite3_close_v2(from);
  from = nullptr;
  sqlite3_close_v2(to);
  to = nullptr;
  if (rename(tmp.c_str(), out_path.c_str()) != 0) {
    return absl::InternalError(
        absl::StrCat("renaming ", tmp, ": ", strerror(errno)));
  }
  return absl::OkStatus();
}

}  // namespace mtmarl::store
