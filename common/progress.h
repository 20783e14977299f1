// File: common/progress.h
//
// Progress reporting for long jobs. On a TTY it redraws one bar line on
// stderr (at most 10 times a second); otherwise it prints a plain line at
// every 10% so logs stay readable. Optional callback for remote reporting.
// Thread-safe: Add() may be called from several threads.
#ifndef MTMARL_COMMON_PROGRESS_H_
#define MTMARL_COMMON_PROGRESS_H_

#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <mutex>
#include <string>

namespace mtmarl {

class Progress {
 public:
  // `total` units of work named `unit` ("episodes", "updates").
  // `enabled` = false silences terminal output (the callback still fires).
  Progress(std::string label, int64_t total, std::string unit,
           bool enabled = true);
  ~Progress();
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;

  void Add(int64_t n = 1);
  void Set(int64_t done);
  // Prints the final line (also called by the destructor).
  void Finish();
  int64_t done() const { return done_.load(); }

  // Called (under the internal lock) with (done, total) whenever output is due.
  void SetCallback(std::function<void(int64_t, int64_t)> callback);

 private:
  void MaybeReport(bool force);

  std::string label_;
  int64_t total_;
  std::string unit_;
  bool enabled_;
  bool tty_;
  bool finished_ = false;
  std::atomic<int64_t> done_{0};
  std::mutex mu_;
  int last_decile_ = -1;
  std::chrono::steady_clock::time_point start_;
  std::chrono::steady_clock::time_point last_draw_;
  std::function<void(int64_t, int64_t)> callback_;
};

}  // namespace mtmarl

#endif  // MTMARL_COMMON_PROGRESS_H_
