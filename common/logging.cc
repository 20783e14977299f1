#include "common/logging.h"

#include <sys/time.h>
#include <unistd.h>

#include <atomic>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <mutex>

#include "nlohmann/json.hpp"

namespace mtmarl {
namespace {

LogLevel LevelFromEnv() {
  const char* value = std::getenv("MTMARL_LOG_LEVEL");
  if (value == nullptr) return LogLevel::kInfo;
  if (std::strcmp(value, "debug") == 0) return LogLevel::kDebug;
  if (std::strcmp(value, "warning") == 0) return LogLevel::kWarning;
  if (std::strcmp(value, "error") == 0) return LogLevel::kError;
  return LogLevel::kInfo;
}

std::atomic<int>& MinLevel() {
  static std::atomic<int> level{static_cast<int>(LevelFromEnv())};
  return level;
}
std::atomic<int> g_format{static_cast<int>(LogFormat::kText)};
std::mutex g_mutex;
std::string& Component() {
  static std::string component;
  return component;
}

const char* LevelName(LogLevel level) {
  switch (level) {
    case LogLevel::kDebug:
      return "debug";
    case LogLevel::kInfo:
      return "info";
    case LogLevel::kWarning:
      return "warning";
    case LogLevel::kError:
      return "error";
    case LogLevel::kFatal:
      return "fatal";
  }
  return "info";
}

const char* Basename(const char* path) {
  const char* slash = std::strrchr(path, '/');
  return slash == nullptr ? path : slash + 1;
}

}  // namespace

void SetMinLogLevel(LogLevel level) { MinLevel() = static_cast<int>(level); }
LogLevel MinLogLevel() { return static_cast<LogLevel>(MinLevel().load()); }
void SetLogFormat(LogFormat format) { g_format = static_cast<int>(format); }
void SetLogComponent(const std::string& component) {
  std::lock_guard<std::mutex> lock(g_mutex);
  Component() = component;
}

namespace internal {

LogMessage::LogMessage(LogLevel level, const char* file, int line)
    : level_(level), file_(file), line_(line) {}

LogMessage::~LogMessage() {
  timeval tv;
  gettimeofday(&tv, nullptr);
  tm local;
  localtime_r(&tv.tv_sec, &local);
  std::string line;
  if (static_cast<LogFormat>(g_format.load()) == LogFormat::kJson) {
    char ts[40];
    std::strftime(ts, sizeof(ts), "%Y-%m-%dT%H:%M:%S", &local);
    char frac[16];
    std::snprintf(frac, sizeof(frac), ".%06ld", static_cast<long>(tv.tv_usec));
    nlohmann::json j = {
        {"ts", std::string(ts) + frac},
        {"level", LevelName(level_)},
        {"pid", getpid()},
        {"src", std::string(Basename(file_)) + ":" + std::to_string(line_)},
        {"msg", stream_.str()}};
    {
      std::lock_guard<std::mutex> lock(g_mutex);
      if (!Component().empty()) j["component"] = Component();
    }
    line =
        j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace) + "\n";
  } else {
    char prefix[96];
    std::snprintf(prefix, sizeof(prefix),
                  "%c%04d%02d%02d %02d:%02d:%02d.%06ld %d %s:%d] ",
                  "DIWEF"[static_cast<int>(level_)], local.tm_year + 1900,
                  local.tm_mon + 1, local.tm_mday, local.tm_hour, local.tm_min,
                  local.tm_sec, static_cast<long>(tv.tv_usec),
                  static_cast<int>(getpid()), Basename(file_), line_);
    line = prefix + stream_.str() + "\n";
  }
  {
    std::lock_guard<std::mutex> lock(g_mutex);
    std::fwrite(line.data(), 1, line.size(), stderr);
    std::fflush(stderr);
  }
  if (level_ == LogLevel::kFatal) std::abort();
}

}  // namespace internal
}  // namespace mtmarl
