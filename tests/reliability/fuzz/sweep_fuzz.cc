// libFuzzer target: the sweep-file parser/expander must reject any input with
// a status (never crash, hang or overflow) and expand valid ones.
#include <cstddef>
#include <cstdint>
#include <string>

#include "server/sweep/sweep.h"
#include "server/sweep/task_catalog.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const mtmarl::sweep::TaskCatalog* catalog = [] {
    auto c = mtmarl::sweep::RegistryTaskCatalog();
    return c.ok() ? *c : nullptr;
  }();
  if (catalog == nullptr) return 0;
  const std::string text(reinterpret_cast<const char*>(data), size);
  mtmarl::sweep::ExpandOptions options;
  options.max_jobs = 5000;  // keep each input cheap
  auto result =
      mtmarl::sweep::ParseAndExpandSweep(text, "fuzz.yaml", *catalog, options);
  if (result.ok() && result->jobs.empty())
    __builtin_trap();  // a valid sweep has jobs
  return 0;
}
