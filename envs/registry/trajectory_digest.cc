#include "envs/registry/trajectory_digest.h"

#include <cinttypes>
#include <cstdio>

#include "absl/strings/match.h"
#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "absl/strings/str_split.h"
#include "absl/strings/strip.h"

namespace mtmarl::envs {
namespace {

constexpr char kMismatch[] = "MISMATCH across threads/persist";

// FNV-1a over bytes.
struct Fnv1a {
  uint64_t h = 1469598103934665603ull;
  void Add(const void* data, size_t n) {
    const uint8_t* p = static_cast<const uint8_t*>(data);
    for (size_t i = 0; i < n; ++i) {
      h ^= p[i];
      h *= 1099511628211ull;
    }
  }
  template <typename T>
  void Add(const std::vector<T>& v) {
    Add(v.data(), v.size() * sizeof(T));
  }
};

}  // namespace

uint64_t DigestRaw(const Task& task, int steps) {
  RawRig rig(task);
  Fnv1a d;
  d.Add(rig.obs);
  d.Add(rig.masks);
  for (int t = 0; t < steps; ++t) {
    const StepResult r = rig.Step();
    const uint8_t flags[2] = {r.terminated, r.truncated};
    d.Add(rig.rewards);
    d.Add(&r.team_reward, sizeof(r.team_reward));
    d.Add(flags, 2);
    d.Add(rig.obs);
    d.Add(rig.masks);
  }
  return d.h;
}

uint64_t DigestVec(const Task& task, int batch, int threads, bool persist,
                   int steps) {
  VecRig rig(task, batch, threads, persist);
  Fnv1a d;
  d.Add(rig.obs);
  d.Add(rig.masks);
  for (int t = 0; t < steps; ++t) {
    rig.Step();
    d.Add(rig.obs);
    d.Add(rig.masks);
    d.Add(rig.rewards);
    d.Add(rig.team);
    d.Add(rig.term);
    d.Add(rig.trunc);
  }
  return d.h;
}

TaskDigest ComputeTaskDigest(const Task& task, bool variants) {
  TaskDigest d;
  d.raw = DigestRaw(task, kDigestRawSteps);
  d.vec = DigestVec(task, kDigestVecBatch, 1, false, kDigestVecSteps);
  if (!variants) return d;
  for (int threads : {1, 2}) {
    for (bool persist : {false, true}) {
      if (threads == 1 && !persist) continue;
      d.consistent =
          d.consistent && DigestVec(task, kDigestVecBatch, threads, persist,
                                    kDigestVecSteps) == d.vec;
    }
  }
  return d;
}

std::string DigestHeaderLine() {
  return absl::StrFormat("%-26s %16s %16s", "task", "raw", "vec");
}

std::string DigestLine(absl::string_view task, const TaskDigest& d) {
  return absl::StrFormat("%-26s %016x %016x%s", task, d.raw, d.vec,
                         d.consistent ? "" : absl::StrCat("  ", kMismatch));
}

absl::StatusOr<std::map<std::string, TaskDigest>> ParseDigests(
    absl::string_view text) {
  std::map<std::string, TaskDigest> out;
  int line_no = 0;
  bool header_seen = false;
  for (absl::string_view line : absl::StrSplit(text, '\n')) {
    ++line_no;
    line = absl::StripAsciiWhitespace(line);
    if (line.empty() || line[0] == '#') continue;
    std::vector<absl::string_view> f =
        absl::StrSplit(line, ' ', absl::SkipEmpty());
    if (!header_seen && f.size() == 3 && f[0] == "task" && f[1] == "raw" &&
        f[2] == "vec") {
      header_seen = true;
      continue;
    }
    TaskDigest d;
    if (f.size() < 3 || f[1].size() != 16 || f[2].size() != 16 ||
        !absl::SimpleHexAtoi(f[1], &d.raw) ||
        !absl::SimpleHexAtoi(f[2], &d.vec)) {
      return absl::InvalidArgumentError(absl::StrCat(
          "digest line ", line_no, " '", line,
          "' is not '<task> <16 hex digits> <16 hex digits>'; regenerate the "
          "file with `bin/env_bench --digest --all`"));
    }
    d.consistent = !absl::StrContains(line, kMismatch);
    if (!out.emplace(std::string(f[0]), d).second) {
      return absl::InvalidArgumentError(absl::StrCat(
          "digest line ", line_no, ": task ", f[0], " appears twice"));
    }
  }
  return out;
}

}  // namespace mtmarl::envs
