// libFuzzer target: the dataset reader's parsing layer — `.zarray` metadata,
// manifest JSON and chunk decoding (zstd or raw) of untrusted bytes. Input:
// JSON text, a NUL byte, then chunk bytes.
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <string>
#include <vector>

#include "nlohmann/json.hpp"
#include "worker/data/dataset.h"
#include "worker/data/zarr.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const uint8_t* nul = static_cast<const uint8_t*>(std::memchr(data, 0, size));
  const size_t json_size =
      nul != nullptr ? static_cast<size_t>(nul - data) : size;
  nlohmann::json j = nlohmann::json::parse(data, data + json_size, nullptr,
                                           /*allow_exceptions=*/false);
  const std::string chunk =
      nul != nullptr ? std::string(reinterpret_cast<const char*>(nul + 1),
                                   size - json_size - 1)
                     : std::string();
  if (!j.is_discarded()) {
    (void)mtmarl::data::DatasetManifest::FromJson(j, "fuzz/manifest.json");
    auto meta = mtmarl::data::ArrayMeta::FromZarrJson(j, "fuzz/.zarray");
    if (meta.ok()) {
      const int64_t bytes = meta->chunk_bytes();
      if (bytes > 0 && bytes <= (1 << 20)) {
        std::vector<char> raw(static_cast<size_t>(bytes));
        (void)mtmarl::data::DecodeChunk(meta->compressor, chunk, raw.data(),
                                        raw.size(), "fuzz/0.0");
      }
    }
  }
  // Decoding arbitrary bytes as zstd must fail cleanly too.
  std::vector<char> raw(4096);
  (void)mtmarl::data::DecodeChunk(mtmarl::data::Compressor::kZstd, chunk,
                                  raw.data(), raw.size(), "fuzz/raw");
  return 0;
}
