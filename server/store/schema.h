// File: server/store/schema.h
//
// The SQLite schema of the coordinator's index and its forward-only
// migrations. Migrate() runs at start-up in one exclusive transaction, before
// any RPC is served; it refuses a database newer than this binary.
// Version bookkeeping: table schema_version (one row per applied step) and
// PRAGMA user_version (kept equal to the highest step).
#ifndef MTMARL_SERVER_STORE_SCHEMA_H_
#define MTMARL_SERVER_STORE_SCHEMA_H_

#include <cstdint>

#include "absl/status/statusor.h"
#include "server/store/db.h"

namespace mtmarl::store {

// The schema version this binary writes.
int LatestSchemaVersion();

// Applies every missing migration step; returns the version now in effect.
absl::StatusOr<int> Migrate(Db* db, int64_t now_ms);

// The version recorded in the file (0 for an empty database).
absl::StatusOr<int> CurrentSchemaVersion(Db* db);

}  // namespace mtmarl::store

#endif  // MTMARL_SERVER_STORE_SCHEMA_H_
