// File: server/store/store_internal.h
//
// Private to the store_*.cc files (not for other code): the pooled read
// connection handle and the small helpers more than one of them uses.
#ifndef MTMARL_SERVER_STORE_STORE_INTERNAL_H_
#define MTMARL_SERVER_STORE_STORE_INTERNAL_H_

#include <memory>
#include <string>
#include <utility>

#include "server/store/db.h"
#include "server/store/store.h"

namespace mtmarl::store {

// A read-only connection borrowed from the pool (Store::Reader()); goes back
// to the pool on destruction.
class Store::ReadConn {
 public:
  ReadConn(Store* store, std::unique_ptr<Db> db)
      : store_(store), db_(std::move(db)) {}
  ReadConn(ReadConn&& o) noexcept : store_(o.store_), db_(std::move(o.db_)) {}
  ~ReadConn() {
    if (db_) store_->ReleaseReader(std::move(db_));
  }
  Db* operator->() { return db_.get(); }
  Db* get() { return db_.get(); }

 private:
  Store* store_;
  std::unique_ptr<Db> db_;
};

namespace internal {

// A state in which a lease is held.
inline bool IsActive(const std::string& state) {
  return state == "LEASED" || state == "RUNNING" || state == "CANCELLING";
}

}  // namespace internal
}  // namespace mtmarl::store

#endif  // MTMARL_SERVER_STORE_STORE_INTERNAL_H_
