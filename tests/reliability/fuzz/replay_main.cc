// Runs a libFuzzer target over its seed corpus without libFuzzer (gcc builds,
// CI): every file under the given directories is fed once, plus a few
// thousand deterministic mutations of each, so the regression corpus and the
// mutation-robustness check run in every test pass.
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "common/rng.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size);

int main(int argc, char** argv) {
  int inputs = 0;
  mtmarl::Rng rng(20261212);
  for (int i = 1; i < argc; ++i) {
    std::error_code ec;
    for (const auto& entry : std::filesystem::directory_iterator(argv[i], ec)) {
      std::ifstream in(entry.path(), std::ios::binary);
      std::string bytes((std::istreambuf_iterator<char>(in)),
                        std::istreambuf_iterator<char>());
      LLVMFuzzerTestOneInput(reinterpret_cast<const uint8_t*>(bytes.data()),
                             bytes.size());
      ++inputs;
      for (int m = 0; m < 300; ++m) {
        std::string mutated = bytes;
        const int edits = 1 + static_cast<int>(rng.Below(4));
        for (int e = 0; e < edits && !mutated.empty(); ++e) {
          const size_t pos = rng.Below(mutated.size());
          switch (rng.Below(3)) {
            case 0:
              mutated[pos] = static_cast<char>(rng.Below(256));
              break;
            case 1:
              mutated.erase(pos, 1 + rng.Below(8));
              break;
            default:
              mutated.insert(pos, 1, "{}[]:,\"0-\n a"[rng.Below(13)]);
              break;
          }
        }
        LLVMFuzzerTestOneInput(reinterpret_cast<const uint8_t*>(mutated.data()),
                               mutated.size());
        ++inputs;
      }
    }
  }
  std::printf("replayed %d inputs\n", inputs);
  return inputs > 0 ? 0 : 1;
}
