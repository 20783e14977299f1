// libFuzzer target: the Flashbax vault decoders (worker/data/vault/) on
// untrusted bytes. The whole input is decoded as an OCDBT manifest, a B+tree
// node and a data-file table; a node that decodes must re-encode to an
// equal node. The input is also split at its first NUL into `.zarray` JSON
// and chunk bytes; the chunk is decoded with the parsed array (when small)
// and with fixed gzip / blosc / zstd arrays. Any crash, sanitizer report or
// abort() is a bug; every error must be a clean absl::Status.
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <string>
#include <vector>

#include "worker/data/vault/ocdbt.h"
#include "worker/data/vault/zarr_v2.h"

namespace {

using namespace mtmarl::data::vault;

void CheckNodeRoundTrip(const BtreeNode& node) {
  auto again = DecodeBtreeNode(EncodeBtreeNode(node, false), "", "fuzz/again");
  if (!again.ok() || again->height != node.height ||
      again->leaves.size() != node.leaves.size() ||
      again->children.size() != node.children.size()) {
    std::abort();
  }
  for (size_t i = 0; i < node.leaves.size(); ++i) {
    if (again->leaves[i].key != node.leaves[i].key ||
        again->leaves[i].value.inline_value !=
            node.leaves[i].value.inline_value ||
        again->leaves[i].value.location.length !=
            node.leaves[i].value.location.length) {
      std::abort();
    }
  }
  for (size_t i = 0; i < node.children.size(); ++i) {
    if (again->children[i].key != node.children[i].key) std::abort();
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string bytes(reinterpret_cast<const char*>(data), size);
  (void)DecodeManifest(bytes, "fuzz/manifest.ocdbt");
  auto node = DecodeBtreeNode(bytes, "t/", "fuzz/node", 1 << 20);
  if (node.ok()) CheckNodeRoundTrip(*node);
  {
    ByteCursor in(bytes, "fuzz/table");
    std::vector<DataFileId> files;
    if (DecodeDataFileTable(in, "", &files).ok()) {
      const std::string enc = EncodeDataFileTable(files);
      ByteCursor again(enc, "fuzz/table2");
      std::vector<DataFileId> files2;
      if (!DecodeDataFileTable(again, "", &files2).ok() || files2 != files) {
        std::abort();
      }
    }
  }
  const size_t nul = bytes.find('\0');
  const std::string json = bytes.substr(0, nul);
  const std::string chunk =
      nul == std::string::npos ? std::string() : bytes.substr(nul + 1);
  auto array = ZarrArray::Parse(json, "fuzz/.zarray");
  if (array.ok() && array->chunk_bytes() <= (1 << 20)) {
    (void)DecodeZarrChunk(*array, chunk, "fuzz/0.0");
    (void)array->FillChunk();
  }
  for (auto id : {ZarrCompressor::Id::kGzip, ZarrCompressor::Id::kBlosc,
                  ZarrCompressor::Id::kZstd}) {
    ZarrArray fixed;
    fixed.shape = fixed.chunks = {1024};
    fixed.dtype = "<f4";
    fixed.compressor.id = id;
    (void)DecodeZarrChunk(fixed, chunk, "fuzz/fixed");
  }
  return 0;
}
