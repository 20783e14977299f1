// File: jobspec/sweep_keys.h
//
// What a sweep file may write in the sections of its jobs (`dataset`,
// `collect`, `model`, `train`, `ablations`, `eval`): each key's type, lower
// bound, choices and default, the default taken from the job structs
// (jobspec/collect_spec.h, model_config.h, algo_config.h, train_config.h,
// eval_spec.h), so the sweep file and the worker share one set of names and
// defaults. The sweep-file parser checks types and bounds at the key's line
// and column with this table; TrainJobConfigFromJson then validates every
// expanded cell. docs/sweep-file.md, 'Keys' lists them.
// Static data; thread-safe.
#ifndef MTMARL_JOBSPEC_SWEEP_KEYS_H_
#define MTMARL_JOBSPEC_SWEEP_KEYS_H_

#include <string>
#include <vector>

#include "nlohmann/json.hpp"

namespace mtmarl::jobspec {

enum class ValueType { kInt, kNumber, kBool, kString };

struct KeySpec {
  const char* key;
  ValueType type;
  // null = no default: the key is absent from a cell unless the file sets
  // it (keeps the job ids of files that do not use it).
  nlohmann::json default_value;
  double min = -1e300;                    // inclusive lower bound (numbers)
  std::vector<std::string> choices = {};  // for strings
  bool required = false;
  bool exclusive_min = false;
};

// The keys of `section`; empty for a section that is not a job's
// (`resources`, `retries` belong to the sweep file alone).
const std::vector<KeySpec>& JobSweepKeys(const std::string& section);

}  // namespace mtmarl::jobspec

#endif  // MTMARL_JOBSPEC_SWEEP_KEYS_H_
