#include "worker/data/vault/zarr_v2.h"

#include <blosc.h>
#include <zlib.h>
#include <zstd.h>

#include <cmath>
#include <cstring>
#include <limits>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"

namespace mtmarl::data::vault {
namespace {

// A chunk larger than this is refused (tensorstore targets ~1 Mi elements).
constexpr int64_t kMaxChunkBytes = int64_t{1} << 30;

absl::Status Bad(const std::string& where, absl::string_view what) {
  return absl::InvalidArgumentError(absl::StrCat(where, ": ", what));
}

absl::Status Loss(const std::string& where, absl::string_view what) {
  return absl::DataLossError(absl::StrCat(where, ": ", what));
}

template <typename T>
void Fill(std::string* out, T v) {
  for (size_t i = 0; i + sizeof(T) <= out->size(); i += sizeof(T))
    std::memcpy(out->data() + i, &v, sizeof(T));
}

absl::StatusOr<std::string> Gunzip(absl::string_view stored, size_t size,
                                   const std::string& where) {
  std::string out(size, '\0');
  z_stream zs{};
  if (inflateInit2(&zs, 16 + MAX_WBITS) != Z_OK) {
    return absl::InternalError("zlib inflateInit2 failed");
  }
  zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(stored.data()));
  zs.avail_in = static_cast<uInt>(stored.size());
  zs.next_out = reinterpret_cast<Bytef*>(out.data());
  zs.avail_out = static_cast<uInt>(size);
  const int rc = inflate(&zs, Z_FINISH);
  const size_t produced = size - zs.avail_out;
  const size_t left = zs.avail_in;
  inflateEnd(&zs);
  if (rc != Z_STREAM_END) {
    return Loss(where, absl::StrCat("gzip chunk does not decode (zlib ", rc,
                                    zs.msg ? absl::StrCat(": ", zs.msg) : "",
                                    "; ", produced, " of ", size, " bytes)"));
  }
  if (produced != size || left != 0) {
    return Loss(where,
                absl::StrCat("gzip chunk decodes to ", produced, " bytes with ",
                             left, " trailing, expected ", size));
  }
  return out;
}

absl::StatusOr<std::string> Gzip(absl::string_view raw, int level) {
  z_stream zs{};
  if (deflateInit2(&zs, level, Z_DEFLATED, 16 + MAX_WBITS, 8,
                   Z_DEFAULT_STRATEGY) != Z_OK) {
    return absl::InternalError("zlib deflateInit2 failed");
  }
  std::string out(deflateBound(&zs, raw.size()), '\0');
  zs.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(raw.data()));
  zs.avail_in = static_cast<uInt>(raw.size());
  zs.next_out = reinterpret_cast<Bytef*>(out.data());
  zs.avail_out = static_cast<uInt>(out.size());
  const int rc = deflate(&zs, Z_FINISH);
  out.resize(out.size() - zs.avail_out);
  deflateEnd(&zs);
  if (rc != Z_STREAM_END) return absl::InternalError("zlib deflate failed");
  return out;
}

}  // namespace

int64_t ZarrArray::chunk_elements() const {
  int64_t n = 1;
  for (int64_t c : chunks) n *= c;
  return n;
}

int64_t ZarrArray::grid(size_t d) const {
  return chunks[d] > 0 ? (shape[d] + chunks[d] - 1) / chunks[d] : 0;
}

std::string ZarrArray::ChunkKey(const std::vector<int64_t>& index) const {
  return absl::StrJoin(index, std::string(1, separator));
}

std::string ZarrArray::FillChunk() const {
  std::string out(static_cast<size_t>(chunk_bytes()), '\0');
  if (fill_value.is_null()) return out;
  double v = 0;
  if (fill_value.is_boolean()) {
    v = fill_value.get<bool>() ? 1 : 0;
  } else if (fill_value.is_number()) {
    v = fill_value.get<double>();
  } else if (fill_value.is_string()) {
    const std::string s = fill_value.get<std::string>();
    v = s == "NaN"         ? std::numeric_limits<double>::quiet_NaN()
        : s == "Infinity"  ? std::numeric_limits<double>::infinity()
        : s == "-Infinity" ? -std::numeric_limits<double>::infinity()
                           : 0.0;
  }
  if (v == 0 && !std::signbit(v)) return out;
  switch (kind) {
    case 'f':
      if (item_size == 4) Fill(&out, static_cast<float>(v));
      if (item_size == 8) Fill(&out, v);
      break;
    case 'b':
      Fill(&out, static_cast<uint8_t>(v != 0));
      break;
    default:
      if (item_size == 1) Fill(&out, static_cast<int8_t>(v));
      if (item_size == 2) Fill(&out, static_cast<int16_t>(v));
      if (item_size == 4) Fill(&out, static_cast<int32_t>(v));
      if (item_size == 8) Fill(&out, static_cast<int64_t>(v));
  }
  return out;
}

absl::StatusOr<ZarrArray> ZarrArray::Parse(absl::string_view json,
                                           const std::string& where) {
  nlohmann::json j = nlohmann::json::parse(json, nullptr, false);
  if (j.is_discarded() || !j.is_object())
    return Bad(where, "not a JSON object");
  ZarrArray a;
  auto ints = [&](const char* name, std::vector<int64_t>* out) -> absl::Status {
    if (!j.contains(name) || !j[name].is_array()) {
      return Bad(where, absl::StrCat("'", name, "' missing or not a list"));
    }
    for (const auto& v : j[name]) {
      if (!v.is_number_integer() || v.get<int64_t>() < 0) {
        return Bad(where, absl::StrCat("'", name, "' holds a non-integer"));
      }
      out->push_back(v.get<int64_t>());
    }
    return absl::OkStatus();
  };
  if (!j.contains("zarr_format") || j["zarr_format"] != 2) {
    return Bad(where, "zarr_format is not 2");
  }
  if (auto st = ints("shape", &a.shape); !st.ok()) return st;
  if (auto st = ints("chunks", &a.chunks); !st.ok()) return st;
  if (a.shape.size() != a.chunks.size()) {
    return Bad(where, "shape and chunks differ in rank");
  }
  int64_t elements = 1;
  for (int64_t c : a.chunks) {
    if (c < 1) return Bad(where, "a chunk dimension is < 1");
    if (elements > kMaxChunkBytes / c) return Bad(where, "chunks too large");
    elements *= c;
  }
  if (!j.contains("dtype") || !j["dtype"].is_string()) {
    return Bad(where, "'dtype' missing");
  }
  a.dtype = j["dtype"].get<std::string>();
  if (a.dtype.size() < 3 || (a.dtype[0] != '<' && a.dtype[0] != '|') ||
      std::string("biuf").find(a.dtype[1]) == std::string::npos) {
    return Bad(where, absl::StrCat("unsupported dtype '", a.dtype,
                                   "' (little-endian b/i/u/f only)"));
  }
  a.kind = a.dtype[1];
  const std::string size = a.dtype.substr(2);
  if (size != "1" && size != "2" && size != "4" && size != "8") {
    return Bad(where, absl::StrCat("unsupported dtype '", a.dtype, "'"));
  }
  a.item_size = size[0] - '0';
  if (a.item_size > 1 && a.dtype[0] != '<') {
    return Bad(where,
               absl::StrCat("dtype '", a.dtype, "' is not little-endian"));
  }
  if (a.kind == 'f' && a.item_size < 4) {
    return Bad(where, absl::StrCat("unsupported dtype '", a.dtype, "'"));
  }
  if (elements > kMaxChunkBytes / a.item_size) {
    return Bad(where, "chunks too large");
  }
  if (j.contains("order") && j["order"] != "C") {
    return Bad(where, "order is not \"C\"");
  }
  if (j.contains("filters") && !j["filters"].is_null() &&
      !(j["filters"].is_array() && j["filters"].empty())) {
    return Bad(where, "filters are not supported");
  }
  if (j.contains("dimension_separator")) {
    const auto& s = j["dimension_separator"];
    if (s == "/") {
      a.separator = '/';
    } else if (s != ".") {
      return Bad(where, "dimension_separator is not \".\" or \"/\"");
    }
  }
  if (j.contains("fill_value")) a.fill_value = j["fill_value"];
  const auto& c = j.contains("compressor") ? j["compressor"] : nlohmann::json();
  if (c.is_null()) {
    a.compressor.id = ZarrCompressor::Id::kNone;
  } else if (!c.is_object() || !c.contains("id") || !c["id"].is_string()) {
    return Bad(where, "compressor has no id");
  } else {
    const std::string id = c["id"].get<std::string>();
    auto num = [&](const char* k, int dflt) {
      return c.contains(k) && c[k].is_number_integer() ? c[k].get<int>() : dflt;
    };
    if (id == "gzip" || id == "zlib") {
      if (id == "zlib") {
        return Bad(where, "compressor 'zlib' is not supported (gzip is)");
      }
      a.compressor.id = ZarrCompressor::Id::kGzip;
      a.compressor.level = num("level", 5);
    } else if (id == "blosc") {
      a.compressor.id = ZarrCompressor::Id::kBlosc;
      a.compressor.level = num("clevel", 5);
      a.compressor.shuffle = num("shuffle", -1);
      a.compressor.blocksize = num("blocksize", 0);
      if (c.contains("cname") && c["cname"].is_string())
        a.compressor.cname = c["cname"].get<std::string>();
    } else if (id == "zstd") {
      a.compressor.id = ZarrCompressor::Id::kZstd;
      a.compressor.level = num("level", 1);
    } else {
      return Bad(where, absl::StrCat("unsupported compressor '", id,
                                     "' (gzip, blosc, zstd or null)"));
    }
  }
  return a;
}

nlohmann::json ZarrArray::ToJson() const {
  nlohmann::json comp;
  switch (compressor.id) {
    case ZarrCompressor::Id::kNone:
      break;
    case ZarrCompressor::Id::kGzip:
      comp = {{"id", "gzip"}, {"level", compressor.level}};
      break;
    case ZarrCompressor::Id::kBlosc:
      comp = {{"id", "blosc"},
              {"cname", compressor.cname},
              {"clevel", compressor.level},
              {"shuffle", compressor.shuffle},
              {"blocksize", compressor.blocksize}};
      break;
    case ZarrCompressor::Id::kZstd:
      comp = {{"id", "zstd"}, {"level", compressor.level}};
      break;
  }
  nlohmann::json j = {{"zarr_format", 2},         {"shape", shape},
                      {"chunks", chunks},         {"dtype", dtype},
                      {"fill_value", fill_value}, {"order", "C"},
                      {"filters", nullptr},       {"compressor", comp}};
  if (separator != '.') j["dimension_separator"] = std::string(1, separator);
  return j;
}

absl::StatusOr<std::string> DecodeZarrChunk(const ZarrArray& array,
                                            absl::string_view stored,
                                            const std::string& where) {
  const size_t size = static_cast<size_t>(array.chunk_bytes());
  switch (array.compressor.id) {
    case ZarrCompressor::Id::kNone:
      if (stored.size() != size) {
        return Loss(where, absl::StrCat("raw chunk has ", stored.size(),
                                        " bytes, expected ", size));
      }
      return std::string(stored);
    case ZarrCompressor::Id::kGzip:
      return Gunzip(stored, size, where);
    case ZarrCompressor::Id::kBlosc: {
      size_t nbytes = 0, cbytes = 0, blocksize = 0;
      if (stored.size() < BLOSC_MIN_HEADER_LENGTH ||
          blosc_cbuffer_validate(stored.data(), stored.size(), &nbytes) != 0) {
        return Loss(where, absl::StrCat("not a valid blosc buffer (",
                                        stored.size(), " bytes)"));
      }
      blosc_cbuffer_sizes(stored.data(), &nbytes, &cbytes, &blocksize);
      if (nbytes != size || cbytes != stored.size()) {
        return Loss(where, absl::StrCat("blosc chunk holds ", nbytes,
                                        " bytes in ", cbytes, " of ",
                                        stored.size(), ", expected ", size));
      }
      std::string out(size, '\0');
      const int n = blosc_decompress_ctx(stored.data(), out.data(), size, 1);
      if (n < 0 || static_cast<size_t>(n) != size) {
        return Loss(where,
                    absl::StrCat("blosc chunk does not decode (", n, ")"));
      }
      return out;
    }
    case ZarrCompressor::Id::kZstd: {
      const unsigned long long content =
          ZSTD_getFrameContentSize(stored.data(), stored.size());
      std::string out(size, '\0');
      const size_t n =
          ZSTD_decompress(out.data(), out.size(), stored.data(), stored.size());
      if (ZSTD_isError(n) || n != size ||
          (content != ZSTD_CONTENTSIZE_UNKNOWN && content != size)) {
        return Loss(where, "zstd chunk does not decode to the chunk size");
      }
      return out;
    }
  }
  return absl::InternalError("unreachable");
}

absl::StatusOr<std::string> EncodeZarrChunk(const ZarrArray& array,
                                            absl::string_view raw) {
  if (raw.size() != static_cast<size_t>(array.chunk_bytes())) {
    return absl::InvalidArgumentError("raw chunk has the wrong size");
  }
  switch (array.compressor.id) {
    case ZarrCompressor::Id::kNone:
      return std::string(raw);
    case ZarrCompressor::Id::kGzip:
      return Gzip(raw, array.compressor.level);
    case ZarrCompressor::Id::kBlosc: {
      // numcodecs' AUTOSHUFFLE: bit shuffle for 1-byte items, else byte.
      int shuffle = array.compressor.shuffle;
      if (shuffle == -1) shuffle = array.item_size == 1 ? 2 : 1;
      std::string out(raw.size() + BLOSC_MAX_OVERHEAD, '\0');
      const int n = blosc_compress_ctx(
          array.compressor.level, shuffle, static_cast<size_t>(array.item_size),
          raw.size(), raw.data(), out.data(), out.size(),
          array.compressor.cname.c_str(),
          static_cast<size_t>(array.compressor.blocksize), 1);
      if (n <= 0) {
        return absl::InvalidArgumentError(absl::StrCat(
            "blosc cannot compress with '", array.compressor.cname, "'"));
      }
      out.resize(static_cast<size_t>(n));
      return out;
    }
    case ZarrCompressor::Id::kZstd: {
      std::string out(ZSTD_compressBound(raw.size()), '\0');
      const size_t n = ZSTD_compress(out.data(), out.size(), raw.data(),
                                     raw.size(), array.compressor.level);
      if (ZSTD_isError(n)) return absl::InternalError("zstd compress failed");
      out.resize(n);
      return out;
    }
  }
  return absl::InternalError("unreachable");
}

}  // namespace mtmarl::data::vault
