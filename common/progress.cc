#include "common/progress.h"

#include <unistd.h>

#include <cstdio>

namespace mtmarl {

Progress::Progress(std::string label, int64_t total, std::string unit,
                   bool enabled)
    : label_(std::move(label)),
      total_(total),
      unit_(std::move(unit)),
      enabled_(enabled),
      tty_(isatty(STDERR_FILENO) != 0),
      start_(std::chrono::steady_clock::now()),
      last_draw_(start_) {}

Progress::~Progress() { Finish(); }

void Progress::SetCallback(std::function<void(int64_t, int64_t)> callback) {
  std::lock_guard<std::mutex> lock(mu_);
  callback_ = std::move(callback);
}

void Progress::Add(int64_t n) {
  done_ += n;
  MaybeReport(false);
}

void Progress::Set(int64_t done) {
  done_ = done;
  MaybeReport(false);
}

void Progress::Finish() {
  std::lock_guard<std::mutex> lock(mu_);
  if (finished_) return;
  finished_ = true;
  const double secs =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start_)
          .count();
  if (callback_) callback_(done_.load(), total_);
  if (!enabled_) return;
  std::fprintf(stderr, "%s%s: %lld/%lld %s in %.1fs (%.1f %s/s)\n",
               tty_ ? "\r\033[K" : "", label_.c_str(),
               static_cast<long long>(done_.load()),
               static_cast<long long>(total_), unit_.c_str(), secs,
               secs > 0 ? static_cast<double>(done_.load()) / secs : 0.0,
               unit_.c_str());
}

void Progress::MaybeReport(bool force) {
  std::unique_lock<std::mutex> lock(mu_, std::try_to_lock);
  if (!lock.owns_lock() || finished_) return;
  const auto now = std::chrono::steady_clock::now();
  const int64_t done = done_.load();
  const int decile = total_ > 0 ? static_cast<int>(10 * done / total_) : 0;
  const bool due = tty_ ? (now - last_draw_ > std::chrono::milliseconds(100))
                        : (decile != last_decile_);
  if (!force && !due) return;
  last_draw_ = now;
  last_decile_ = decile;
  if (callback_) callback_(done, total_);
  if (!enabled_) return;
  const double secs = std::chrono::duration<double>(now - start_).count();
  const double rate = secs > 0 ? static_cast<double>(done) / secs : 0.0;
  const double eta = rate > 0 ? static_cast<double>(total_ - done) / rate : 0.0;
  if (tty_) {
    constexpr int kWidth = 30;
    const int filled =
        total_ > 0 ? static_cast<int>(kWidth * done / total_) : 0;
    std::string bar(filled, '#');
    bar.append(kWidth - filled, '.');
    std::fprintf(stderr, "\r\033[K%s [%s] %lld/%lld %s  %.1f/s  eta %.0fs",
                 label_.c_str(), bar.c_str(), static_cast<long long>(done),
                 static_cast<long long>(total_), unit_.c_str(), rate, eta);
  } else {
    std::fprintf(stderr, "%s: %lld/%lld %s (%d%%, %.1f/s, eta %.0fs)\n",
                 label_.c_str(), static_cast<long long>(done),
                 static_cast<long long>(total_), unit_.c_str(), decile * 10,
                 rate, eta);
  }
  std::fflush(stderr);
}

}  // namespace mtmarl
