// File: common/logging.h
//
// Minimal leveled logging to stderr (Debian's Abseil has no absl/log).
//
//   MT_LOG(INFO) << "loaded " << n << " tasks";
//   MT_LOG(ERROR) << status;
//
// Lines look like `I20261212 22:50:01.123456 1234 lbf.cc:42] message`, or one
// JSON object per line after SetLogFormat(LogFormat::kJson) (for log shippers).
// The minimum level is read once from $MTMARL_LOG_LEVEL (debug|info|warning|
// error; default info) and can be changed with SetMinLogLevel.
// Thread-safe: each message is written with a single locked write.
#ifndef MTMARL_COMMON_LOGGING_H_
#define MTMARL_COMMON_LOGGING_H_

#include <sstream>
#include <string>

namespace mtmarl {

enum class LogLevel {
  kDebug = 0,
  kInfo = 1,
  kWarning = 2,
  kError = 3,
  kFatal = 4
};
enum class LogFormat { kText, kJson };

void SetMinLogLevel(LogLevel level);
LogLevel MinLogLevel();
void SetLogFormat(LogFormat format);
// Sets a component tag written with every line (e.g. "mtcoord", "mtworker-3").
void SetLogComponent(const std::string& component);

namespace internal {

// Collects one message and writes it on destruction. kFatal aborts.
class LogMessage {
 public:
  LogMessage(LogLevel level, const char* file, int line);
  ~LogMessage();
  LogMessage(const LogMessage&) = delete;
  LogMessage& operator=(const LogMessage&) = delete;
  std::ostream& stream() { return stream_; }

 private:
  LogLevel level_;
  const char* file_;
  int line_;
  std::ostringstream stream_;
};

// Swallows the stream when a message is below the minimum level.
struct LogVoidify {
  void operator&(std::ostream&) {}
};

}  // namespace internal
}  // namespace mtmarl

#define MT_LOG_LEVEL_DEBUG ::mtmarl::LogLevel::kDebug
#define MT_LOG_LEVEL_INFO ::mtmarl::LogLevel::kInfo
#define MT_LOG_LEVEL_WARNING ::mtmarl::LogLevel::kWarning
#define MT_LOG_LEVEL_ERROR ::mtmarl::LogLevel::kError
#define MT_LOG_LEVEL_FATAL ::mtmarl::LogLevel::kFatal

#define MT_LOG(severity)                                                      \
  (MT_LOG_LEVEL_##severity < ::mtmarl::MinLogLevel())                         \
      ? (void)0                                                               \
      : ::mtmarl::internal::LogVoidify() &                                    \
            ::mtmarl::internal::LogMessage(MT_LOG_LEVEL_##severity, __FILE__, \
                                           __LINE__)                          \
                .stream()

// Invariant check: logs and aborts when `cond` is false. For programming
// errors only; recoverable errors return absl::Status.
#define MT_CHECK(cond)                                                    \
  (cond) ? (void)0                                                        \
         : ::mtmarl::internal::LogVoidify() &                             \
               ::mtmarl::internal::LogMessage(::mtmarl::LogLevel::kFatal, \
                                              __FILE__, __LINE__)         \
                       .stream()                                          \
                   << "Check failed: " #cond " "

#endif  // MTMARL_COMMON_LOGGING_H_
