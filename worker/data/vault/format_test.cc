// Tests of the vault format layer: OCDBT envelope, data-file table,
// manifest, B+tree nodes, and zarr v2 metadata and chunk codecs.
//
// Sources of the test vectors (facts only, no code taken):
//  * CRC-32C check values: RFC 3720 (iSCSI), appendix B.4, and the common
//    "123456789" check value of CRC-32C.
//  * Data-file tables: tensorstore, tensorstore/kvstore/ocdbt/format/
//    data_file_id_codec_test.cc (Empty, Prefixes, PrefixEqualToShorterBasePath,
//    PrefixEqualToPrevShorterBasePath, PrefixEqualToPrevPathLength and the
//    *TooLong / *LongerThan* error cases), raw column encodings.
//  * B+tree nodes: tensorstore .../format/btree_test.cc (the Corrupt* bodies,
//    LeafNodeRoundTrip, InteriorNodeRoundTrip, InteriorNodeBasePath).
//  * Manifests: tensorstore .../format/manifest_test.cc (GetSimpleManifest's
//    values; CorruptMagic, CorruptLength, InvalidVersion, CorruptChecksum)
//    and config_test.cc (the default config).
//  * Hand-built node and manifest bytes below: written from the format
//    description in docs/datasets.md, CRCs from an independent bitwise
//    CRC-32C in Python.
//  * testdata/numcodecs_*.bin and zarr213_gzip.zarray: written by Debian 12's
//    python3-numcodecs 0.11 / python3-zarr 2.13.6 (the real zarr codecs), from
//    arange(64, float32) * 0.5 and arange(64) % 3 == 0.
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "worker/data/vault/ocdbt.h"
#include "worker/data/vault/zarr_v2.h"

namespace mtmarl::data::vault {
namespace {

using ::mtmarl::testing::StatusIs;
using ::testing::ElementsAre;
using ::testing::HasSubstr;

std::string Bytes(std::initializer_list<int> b) {
  std::string s;
  for (int x : b) s.push_back(static_cast<char>(x));
  return s;
}

std::string Varints(const std::vector<uint64_t>& v) {
  std::string s;
  for (uint64_t x : v) {
    while (x >= 0x80) {
      s.push_back(static_cast<char>((x & 0x7f) | 0x80));
      x >>= 7;
    }
    s.push_back(static_cast<char>(x));
  }
  return s;
}

// tensorstore's EncodeRawDataFileTable: the four columns, verbatim.
std::string RawTable(const std::vector<uint64_t>& prefix,
                     const std::vector<uint64_t>& suffix,
                     const std::vector<uint64_t>& base,
                     const std::string& data) {
  return Varints({suffix.size()}) + Varints(prefix) + Varints(suffix) +
         Varints(base) + data;
}

absl::StatusOr<std::vector<DataFileId>> Table(
    const std::string& bytes, const std::string& transitive = "") {
  ByteCursor in(bytes, "table");
  std::vector<DataFileId> files;
  absl::Status st = DecodeDataFileTable(in, transitive, &files);
  if (!st.ok()) return st;
  return files;
}

std::string Testdata(const std::string& name) {
  const char* src = std::getenv("MTMARL_SOURCE_DIR");
  const std::string path =
      std::string(src ? src : ".") + "/worker/data/vault/testdata/" + name;
  std::ifstream in(path, std::ios::binary);
  EXPECT_TRUE(in.good()) << path;
  return std::string(std::istreambuf_iterator<char>(in), {});
}

MATCHER_P2(FileIs, base, rel, "") {
  return arg.base_path == base && arg.relative_path == rel;
}

TEST(Crc32cTest, CheckValues) {
  EXPECT_EQ(Crc32c("123456789"), 0xE3069283u);
  EXPECT_EQ(Crc32c(std::string(32, '\0')), 0x8A9136AAu);
  // Incremental = one shot.
  EXPECT_EQ(Crc32c("56789", Crc32c("1234")), 0xE3069283u);
}

TEST(ByteCursorTest, VarintsAreLeb128AndBounded) {
  const std::string bytes = Bytes({0x00, 0x7f, 0x80, 0x01, 0xc8, 0x01});
  ByteCursor in(bytes, "v");
  uint64_t v = 0;
  ASSERT_OK(in.Varint(&v));
  EXPECT_EQ(v, 0u);
  ASSERT_OK(in.Varint(&v));
  EXPECT_EQ(v, 127u);
  ASSERT_OK(in.Varint(&v));
  EXPECT_EQ(v, 128u);
  ASSERT_OK(in.Varint(&v));
  EXPECT_EQ(v, 200u);
  EXPECT_THAT(in.Varint(&v), StatusIs(absl::StatusCode::kDataLoss));
  // Nine continuation bytes, then a tenth byte carrying bits above 2^64.
  const std::string too_long = std::string(9, '\xff') + "\x02";
  ByteCursor over(too_long, "over");
  EXPECT_THAT(over.Varint(&v), StatusIs(absl::StatusCode::kDataLoss));
  const std::string big = Varints({65536});
  ByteCursor wide(big, "wide");
  EXPECT_THAT(wide.VarintAtMost(65535, &v, "len"),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("len 65536")));
}

// ------------------------------------------------------------ envelope

TEST(EnvelopeTest, HandBuiltLeafNodeBytesDecode) {
  // Leaf node: table {"" + "d/ab"}, keys "k/a" (inline "xy") and "k/b"
  // (out of line: d/ab bytes [3, 203)).
  const std::string enc =
      Bytes({0x0c, 0xdb, 0x20, 0xde, 0x2b, 0x00, 0x00, 0x00, 0x00, 0x00, 0x00,
             0x00, 0x00, 0x00, 0x00, 0x01, 0x04, 0x00, 0x64, 0x2f, 0x61, 0x62,
             0x02, 0x02, 0x03, 0x01, 0x6b, 0x2f, 0x61, 0x62, 0x02, 0xc8, 0x01,
             0x00, 0x01, 0x00, 0x03, 0x78, 0x79, 0xdd, 0x20, 0x42, 0xc9});
  ASSERT_OK_AND_ASSIGN(BtreeNode node, DecodeBtreeNode(enc, "", "node"));
  EXPECT_EQ(node.height, 0);
  ASSERT_EQ(node.leaves.size(), 2u);
  EXPECT_EQ(node.leaves[0].key, "k/a");
  EXPECT_TRUE(node.leaves[0].value.is_inline);
  EXPECT_EQ(node.leaves[0].value.inline_value, "xy");
  EXPECT_EQ(node.leaves[1].key, "k/b");
  EXPECT_FALSE(node.leaves[1].value.is_inline);
  EXPECT_EQ(node.leaves[1].value.location.file.path(), "d/ab");
  EXPECT_EQ(node.leaves[1].value.location.offset, 3u);
  EXPECT_EQ(node.leaves[1].value.location.length, 200u);
  // Our encoder writes exactly these bytes.
  EXPECT_EQ(EncodeBtreeNode(node, /*zstd=*/false), enc);
}

TEST(EnvelopeTest, CorruptionsAreDataLoss) {
  const std::string enc = EncodeEnvelope(kManifestMagic, "body", false);
  ASSERT_OK_AND_ASSIGN(std::string body,
                       DecodeEnvelope(enc, kManifestMagic, "m"));
  EXPECT_EQ(body, "body");
  // manifest_test CorruptMagic: "abcd" in place of the magic.
  EXPECT_THAT(DecodeEnvelope("abcd" + enc.substr(4), kManifestMagic, "m"),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("magic")));
  // The wrong kind of node.
  EXPECT_THAT(DecodeEnvelope(enc, kBtreeNodeMagic, "m"),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("magic")));
  // CorruptLength: one byte appended; and truncated.
  EXPECT_THAT(DecodeEnvelope(enc + "x", kManifestMagic, "m"),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("length")));
  EXPECT_THAT(
      DecodeEnvelope(enc.substr(0, enc.size() - 1), kManifestMagic, "m"),
      StatusIs(absl::StatusCode::kDataLoss, HasSubstr("length")));
  EXPECT_THAT(DecodeEnvelope(enc.substr(0, 10), kManifestMagic, "m"),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("truncated")));
  // InvalidVersion: byte 12 (the version varint) set to 1.
  std::string v1 = enc;
  v1[12] = 1;
  EXPECT_THAT(DecodeEnvelope(v1, kManifestMagic, "m"),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("version 1")));
  // CorruptChecksum: last byte + 1.
  std::string crc = enc;
  crc.back() = static_cast<char>(crc.back() + 1);
  EXPECT_THAT(DecodeEnvelope(crc, kManifestMagic, "m"),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("CRC-32C")));
  // A flipped body byte is caught by the CRC too.
  std::string flipped = enc;
  flipped[15] ^= 0x20;
  EXPECT_THAT(DecodeEnvelope(flipped, kManifestMagic, "m"),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("CRC-32C")));
}

TEST(EnvelopeTest, ZstdBodyRoundTripsAndBadStreamsFail) {
  const std::string body(5000, 'q');
  const std::string enc = EncodeEnvelope(kBtreeNodeMagic, body, true);
  EXPECT_LT(enc.size(), 200u);
  EXPECT_EQ(static_cast<uint8_t>(enc[13]), 1);  // compression = zstd
  ASSERT_OK_AND_ASSIGN(std::string got,
                       DecodeEnvelope(enc, kBtreeNodeMagic, "n"));
  EXPECT_EQ(got, body);
  EXPECT_THAT(DecodeEnvelope(enc, kBtreeNodeMagic, "n", 4999),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("exceeds")));
  // compression 1 over bytes that are not zstd (CRC made valid).
  std::string bad = EncodeEnvelope(kBtreeNodeMagic, "notzstd", false);
  bad[13] = 1;
  bad.resize(bad.size() - 4);
  const uint32_t c = Crc32c(bad);
  for (int i = 0; i < 4; ++i) bad.push_back(static_cast<char>(c >> (8 * i)));
  EXPECT_THAT(DecodeEnvelope(bad, kBtreeNodeMagic, "n"),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("zstd")));
  // Unknown compression 2.
  std::string two = EncodeEnvelope(kBtreeNodeMagic, "x", false);
  two[13] = 2;
  two.resize(two.size() - 4);
  const uint32_t c2 = Crc32c(two);
  for (int i = 0; i < 4; ++i) two.push_back(static_cast<char>(c2 >> (8 * i)));
  EXPECT_THAT(
      DecodeEnvelope(two, kBtreeNodeMagic, "n"),
      StatusIs(absl::StatusCode::kDataLoss, HasSubstr("compression 2")));
}

// ------------------------------------------------------------ data files

TEST(DataFileTableTest, TensorstoreVectorsDecode) {
  ASSERT_OK_AND_ASSIGN(auto empty, Table(Bytes({0})));
  EXPECT_TRUE(empty.empty());
  EXPECT_EQ(EncodeDataFileTable({}), Bytes({0}));
  ASSERT_OK_AND_ASSIGN(auto a, Table(RawTable({2}, {5, 1}, {4, 2}, "abcdxy")));
  EXPECT_THAT(a, ElementsAre(FileIs("abcd", "x"), FileIs("ab", "y")));
  ASSERT_OK_AND_ASSIGN(auto t,
                       Table(RawTable({2}, {5, 1}, {4, 2}, "abcdxy"), "t/"));
  EXPECT_THAT(t, ElementsAre(FileIs("t/abcd", "x"), FileIs("t/ab", "y")));
  ASSERT_OK_AND_ASSIGN(auto b, Table(RawTable({2}, {3, 3}, {2, 4}, "abxcdy")));
  EXPECT_THAT(b, ElementsAre(FileIs("ab", "x"), FileIs("abcd", "y")));
  ASSERT_OK_AND_ASSIGN(auto c, Table(RawTable({4}, {4, 1}, {2, 2}, "abcde")));
  EXPECT_THAT(c, ElementsAre(FileIs("ab", "cd"), FileIs("ab", "cde")));
}

TEST(DataFileTableTest, TensorstoreErrorVectorsAreDataLoss) {
  const auto loss = [](const std::string& bytes, const char* what) {
    EXPECT_THAT(Table(bytes).status(),
                StatusIs(absl::StatusCode::kDataLoss, HasSubstr(what)))
        << what;
  };
  loss("", "end of data");                           // Truncated
  loss(Varints({1, 65536}), "path_suffix_length");   // SuffixLengthTooLong
  loss(Varints({1, 5, 65536}), "base_path_length");  // BasePathLengthTooLong
  loss(Varints({2, 65536}), "path_prefix_length");   // PrefixLengthTooLong
  loss(Varints({1, 5, 6}) + "abcde",
       "base_path_length");  // BasePathLongerThanPath
  loss(Varints({2, 2, 2, 0, 0, 1}) + "ab",
       "path_prefix_length");  // ...PrevBasePath
  loss(RawTable({60000}, {8, 0}, {0, 0}, "AAAAAAAA"), "path_prefix_length");
  loss(RawTable({1000}, {3, 0}, {2, 2}, "abc"), "path_prefix_length");
  loss(RawTable({3}, {2, 2}, {2, 2}, "abcd"), "path_prefix_length");
  loss(Varints({(1 << 20) + 1}), "num_files");  // NumFilesTooLarge
}

TEST(DataFileTableTest, PrefixesRoundTrip) {
  // tensorstore's DataFileBuilderTest.Prefixes list (already sorted).
  const std::vector<DataFileId> files = {
      {"", ""},   {"", "a"},    {"", "ab"},    {"", "ac"},
      {"a", ""},  {"a", "x"},   {"a", "xy"},   {"a", "xyz"},
      {"ab", ""}, {"ab", "xy"}, {"ab", "xyz"}, {"ac", "xy"}};
  ASSERT_OK_AND_ASSIGN(auto got, Table(EncodeDataFileTable(files)));
  EXPECT_EQ(got, files);
}

// ------------------------------------------------------------ manifest

TEST(ManifestTest, HandBuiltSimpleManifestDecodes) {
  // GetSimpleManifest's version (gen 1, height 0, offset 10, length 42,
  // 8 keys, 220 tree bytes, 101 indirect bytes, commit time 1) with the
  // default config, its file as "" + "d/abc".
  std::string body(16, '\0');
  body += Bytes({0x00, 0x64, 0x80, 0x80, 0x80, 0x04, 0x04, 0x01, 0, 0, 0, 0});
  body += Bytes({0x01, 0x05, 0x00}) + "d/abc";
  body += Bytes({0x01, 0x01, 0x00, 0x00, 0x0a, 0x2a, 0x08, 0xdc, 0x01, 0x65});
  body += Bytes({1, 0, 0, 0, 0, 0, 0, 0, 0x00});
  ASSERT_OK_AND_ASSIGN(
      OcdbtManifest m,
      DecodeManifest(EncodeEnvelope(kManifestMagic, body, false), "m"));
  EXPECT_EQ(m.config.manifest_kind, 0);
  EXPECT_EQ(m.config.max_inline_value_bytes, 100u);
  EXPECT_EQ(m.config.max_decoded_node_bytes, 8u << 20);
  EXPECT_EQ(m.config.version_tree_arity_log2, 4);
  EXPECT_EQ(m.config.compression, 1u);
  ASSERT_EQ(m.versions.size(), 1u);
  const VersionRef& v = m.versions[0];
  EXPECT_EQ(v.generation, 1u);
  EXPECT_EQ(v.root_height, 0);
  EXPECT_EQ(v.root.file.path(), "d/abc");
  EXPECT_EQ(v.root.offset, 10u);
  EXPECT_EQ(v.root.length, 42u);
  EXPECT_EQ(v.stats.num_keys, 8u);
  EXPECT_EQ(v.stats.num_tree_bytes, 220u);
  EXPECT_EQ(v.stats.num_indirect_value_bytes, 101u);
  EXPECT_EQ(v.commit_time, 1u);
  // Our encoder agrees byte for byte (compression flag aside).
  m.config.compression = 1;
  std::string ours = EncodeManifest(m);
  ASSERT_OK_AND_ASSIGN(std::string ours_body,
                       DecodeEnvelope(ours, kManifestMagic, "m"));
  EXPECT_EQ(ours_body, body);

  // Older builds: no manifest_kind byte after the uuid.
  std::string old = body;
  old.erase(16, 1);
  ASSERT_OK_AND_ASSIGN(
      OcdbtManifest o,
      DecodeManifest(EncodeEnvelope(kManifestMagic, old, false), "m"));
  EXPECT_EQ(o.config.max_inline_value_bytes, 100u);
  ASSERT_EQ(o.versions.size(), 1u);
  EXPECT_EQ(o.versions[0].root.length, 42u);
}

TEST(ManifestTest, NumberedConfigOnlyAndBadFields) {
  OcdbtManifest m;
  m.versions.push_back(VersionRef{});
  m.versions[0].root.file = {"", "d/x"};
  m.versions[0].root.length = 5;
  ASSERT_OK_AND_ASSIGN(OcdbtManifest c,
                       DecodeManifest(EncodeManifest(m, true), "m"));
  EXPECT_EQ(c.config.manifest_kind, 1);
  EXPECT_TRUE(c.versions.empty());
  // Zero versions, bad arity, root file id out of range.
  std::string cfg(16, '\0');
  cfg += Bytes({0x00, 0x64, 0x01, 0x04, 0x00});
  EXPECT_THAT(DecodeManifest(EncodeEnvelope(kManifestMagic,
                                            cfg + Bytes({0x00, 0x00}), false),
                             "m"),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("no version")));
  std::string arity(16, '\0');
  arity += Bytes({0x00, 0x64, 0x01, 0x00, 0x00});
  EXPECT_THAT(DecodeManifest(EncodeEnvelope(kManifestMagic, arity, false), "m"),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("arity")));
  std::string bad_file =
      cfg + Bytes({0x01, 0x01, 0x00}) + "x" + Bytes({0x01, 0x01, 0x00, 0x03});
  EXPECT_THAT(
      DecodeManifest(EncodeEnvelope(kManifestMagic, bad_file, false), "m"),
      StatusIs(absl::StatusCode::kDataLoss, HasSubstr("data file id 3")));
}

// ------------------------------------------------------------ b+tree

absl::Status RawNode(const std::string& body) {
  return DecodeBtreeNode(EncodeEnvelope(kBtreeNodeMagic, body, false), "", "n")
      .status();
}

TEST(BtreeNodeTest, TensorstoreCorruptBodiesAreDataLoss) {
  EXPECT_THAT(RawNode(""), StatusIs(absl::StatusCode::kDataLoss));
  EXPECT_THAT(RawNode(Bytes({0})), StatusIs(absl::StatusCode::kDataLoss));
  EXPECT_THAT(RawNode(Bytes({0, 0, 0, 0})),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("empty")));
  EXPECT_THAT(RawNode(Bytes({1, 0, 0, 0})),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("empty")));
}

TEST(BtreeNodeTest, KeyAndValueColumnsAreChecked) {
  // Leaf, no files, 2 entries, prefix[1] = 4 > len("a").
  EXPECT_THAT(
      RawNode(Bytes({0, 0, 2, 4, 1, 1}) + "ab" + Bytes({0, 0, 0, 0})),
      StatusIs(absl::StatusCode::kDataLoss, HasSubstr("prefix length")));
  // Keys "b" then "a": not increasing.
  EXPECT_THAT(RawNode(Bytes({0, 0, 2, 0, 1, 1}) + "ba" + Bytes({0, 0, 0, 0})),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("increasing")));
  // value_kind 2.
  EXPECT_THAT(RawNode(Bytes({0, 0, 1, 1}) + "a" + Bytes({0, 2})),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("value_kind")));
  // Out-of-line value naming file 0 of an empty table.
  EXPECT_THAT(RawNode(Bytes({0, 0, 1, 1}) + "a" + Bytes({5, 1, 0, 0})),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("data file id")));
  // Inline value longer than the node.
  EXPECT_THAT(RawNode(Bytes({0, 0, 1, 1}) + "a" + Bytes({9, 0}) + "xy"),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("end of data")));
  // Trailing bytes.
  EXPECT_THAT(RawNode(Bytes({0, 0, 1, 1}) + "a" + Bytes({1, 0}) + "xy"),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("trailing")));
  // num_entries larger than the node could hold.
  EXPECT_THAT(RawNode(Bytes({0, 0, 0x80, 0x80, 0x04})),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("num_entries")));
}

TEST(BtreeNodeTest, LeafRoundTripInlineAndZstd) {
  BtreeNode node;
  node.leaves.push_back({"abc", ValueRef{true, "value1", {}}});
  node.leaves.push_back({"abd", ValueRef{true, "value2", {}}});
  ValueRef ool;
  ool.is_inline = false;
  ool.location = {{"", "d/0123"}, 77, 1000};
  node.leaves.push_back({"abe/long", ool});
  for (bool zstd : {false, true}) {
    ASSERT_OK_AND_ASSIGN(BtreeNode got,
                         DecodeBtreeNode(EncodeBtreeNode(node, zstd), "", "n"));
    ASSERT_EQ(got.leaves.size(), 3u);
    for (size_t i = 0; i < 3; ++i) {
      EXPECT_EQ(got.leaves[i].key, node.leaves[i].key);
      EXPECT_EQ(got.leaves[i].value.is_inline, node.leaves[i].value.is_inline);
      EXPECT_EQ(got.leaves[i].value.inline_value,
                node.leaves[i].value.inline_value);
    }
    EXPECT_EQ(got.leaves[2].value.location.offset, 77u);
    EXPECT_EQ(got.leaves[2].value.location.length, 1000u);
    EXPECT_EQ(got.leaves[2].value.location.file.path(), "d/0123");
  }
}

TEST(BtreeNodeTest, InteriorRoundTripWithBasePath) {
  BtreeNode node;
  node.height = 2;
  BtreeNode::Child a, b;
  a.key = "abc";
  a.subtree_common_prefix_length = 1;
  a.location = {{"abc", "def"}, 5, 6};
  a.stats = {5, 200, 100};
  b.key = "def";
  b.subtree_common_prefix_length = 1;
  b.location = {{"abc1", "def1"}, 42, 9};
  b.stats = {8, 220, 101};
  node.children = {a, b};
  ASSERT_OK_AND_ASSIGN(
      BtreeNode got, DecodeBtreeNode(EncodeBtreeNode(node, true), "xyz/", "n"));
  EXPECT_EQ(got.height, 2);
  ASSERT_EQ(got.children.size(), 2u);
  EXPECT_EQ(got.children[0].key, "abc");
  EXPECT_EQ(got.children[1].subtree_common_prefix_length, 1u);
  EXPECT_THAT(got.children[0].location.file, FileIs("xyz/abc", "def"));
  EXPECT_THAT(got.children[1].location.file, FileIs("xyz/abc1", "def1"));
  EXPECT_EQ(got.children[1].location.offset, 42u);
  EXPECT_EQ(got.children[1].location.length, 9u);
  EXPECT_EQ(got.children[1].stats.num_keys, 8u);
  EXPECT_EQ(got.children[1].stats.num_tree_bytes, 220u);
  EXPECT_EQ(got.children[1].stats.num_indirect_value_bytes, 101u);
}

// ------------------------------------------------------------ zarr v2

TEST(ZarrArrayTest, ParsesZarrWrittenMetadataAndChunkKeys) {
  ASSERT_OK_AND_ASSIGN(ZarrArray a,
                       ZarrArray::Parse(Testdata("zarr213_gzip.zarray"), "z"));
  EXPECT_EQ(a.shape, (std::vector<int64_t>{1, 100, 3, 30}));
  EXPECT_EQ(a.chunks, (std::vector<int64_t>{1, 11650, 3, 30}));
  EXPECT_EQ(a.kind, 'f');
  EXPECT_EQ(a.item_size, 4);
  EXPECT_EQ(a.compressor.id, ZarrCompressor::Id::kGzip);
  EXPECT_EQ(a.compressor.level, 5);
  EXPECT_EQ(a.ChunkKey({0, 3, 0, 0}), "0.3.0.0");
  EXPECT_EQ(a.grid(1), 1);
  ASSERT_OK_AND_ASSIGN(ZarrArray again,
                       ZarrArray::Parse(a.ToJson().dump(), "z"));
  EXPECT_EQ(again.ToJson(), a.ToJson());
}

TEST(ZarrArrayTest, RejectsUnsupportedMetadata) {
  const std::string base =
      R"({"zarr_format":2,"shape":[1,4],"chunks":[1,4],"dtype":"<f4",)"
      R"("order":"C","filters":null,"fill_value":null,)";
  const auto bad = [&](const std::string& tail, const char* what) {
    EXPECT_THAT(ZarrArray::Parse(base + tail, "leaf/.zarray").status(),
                StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr(what)))
        << tail;
  };
  bad(R"("compressor":{"id":"lzma"}})", "lzma");
  bad(R"("compressor":null,"order":"F"})", "order");
  bad(R"("compressor":null,"filters":[{"id":"delta"}]})", "filters");
  EXPECT_THAT(ZarrArray::Parse(R"({"zarr_format":2,"shape":[2],"chunks":[2],)"
                               R"("dtype":">f4","compressor":null})",
                               "z")
                  .status(),
              StatusIs(absl::StatusCode::kInvalidArgument, HasSubstr(">f4")));
  EXPECT_THAT(ZarrArray::Parse("{", "z").status(),
              StatusIs(absl::StatusCode::kInvalidArgument));
}

ZarrArray Array(const char* dtype, std::vector<int64_t> chunks,
                ZarrCompressor::Id id) {
  ZarrArray a;
  a.shape = chunks;
  a.chunks = chunks;
  a.dtype = dtype;
  a.kind = dtype[1];
  a.item_size = dtype[2] - '0';
  a.compressor.id = id;
  return a;
}

std::string Arange() {
  std::string raw(64 * 4, '\0');
  for (int i = 0; i < 64; ++i) {
    const float f = 0.5f * static_cast<float>(i);
    std::memcpy(raw.data() + 4 * i, &f, 4);
  }
  return raw;
}

TEST(ZarrChunkTest, DecodesNumcodecsGzipAndBloscBytes) {
  ZarrArray f4 = Array("<f4", {4, 16}, ZarrCompressor::Id::kGzip);
  ASSERT_OK_AND_ASSIGN(
      std::string g,
      DecodeZarrChunk(f4, Testdata("numcodecs_gzip5_f4.bin"), "g"));
  EXPECT_EQ(g, Arange());
  f4.compressor.id = ZarrCompressor::Id::kBlosc;
  ASSERT_OK_AND_ASSIGN(
      std::string bl,
      DecodeZarrChunk(f4, Testdata("numcodecs_blosc_lz4_f4.bin"), "b"));
  EXPECT_EQ(bl, Arange());
  ZarrArray b1 = Array("|b1", {64}, ZarrCompressor::Id::kBlosc);
  ASSERT_OK_AND_ASSIGN(
      std::string bits,
      DecodeZarrChunk(b1, Testdata("numcodecs_blosc_lz4_b1.bin"), "b"));
  for (int i = 0; i < 64; ++i) EXPECT_EQ(bits[i], i % 3 == 0 ? 1 : 0) << i;
  // The "memcpyed" 4-byte vault_index chunk: header flag 0x02, raw bytes.
  const std::string index = Testdata("numcodecs_blosc_lz4_i4_index.bin");
  ASSERT_EQ(index.size(), 20u);
  EXPECT_TRUE(static_cast<uint8_t>(index[2]) & 0x02);
  ZarrArray i4 = Array("<i4", {1}, ZarrCompressor::Id::kBlosc);
  ASSERT_OK_AND_ASSIGN(std::string seven,
                       DecodeZarrChunk(i4, index, "vault_index/0"));
  EXPECT_EQ(seven, Bytes({7, 0, 0, 0}));
}

TEST(ZarrChunkTest, EncodeDecodeRoundTripsEveryCodec) {
  for (auto id : {ZarrCompressor::Id::kNone, ZarrCompressor::Id::kGzip,
                  ZarrCompressor::Id::kBlosc, ZarrCompressor::Id::kZstd}) {
    ZarrArray a = Array("<f4", {4, 16}, id);
    ASSERT_OK_AND_ASSIGN(std::string enc, EncodeZarrChunk(a, Arange()));
    ASSERT_OK_AND_ASSIGN(std::string dec, DecodeZarrChunk(a, enc, "c"));
    EXPECT_EQ(dec, Arange()) << static_cast<int>(id);
  }
}

TEST(ZarrChunkTest, CorruptTruncatedAndWrongSizeChunksAreDataLoss) {
  ZarrArray g = Array("<f4", {4, 16}, ZarrCompressor::Id::kGzip);
  const std::string gz = Testdata("numcodecs_gzip5_f4.bin");
  EXPECT_THAT(DecodeZarrChunk(g, gz.substr(0, gz.size() / 2), "obs./0.0"),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("obs./0.0")));
  std::string flipped = gz;
  flipped[gz.size() / 2] ^= 0x55;
  EXPECT_THAT(DecodeZarrChunk(g, flipped, "obs./0.0"),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("obs./0.0")));
  EXPECT_THAT(DecodeZarrChunk(g, gz + "junk", "obs./0.0"),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("trailing")));
  ZarrArray small = Array("<f4", {4, 8}, ZarrCompressor::Id::kGzip);
  EXPECT_THAT(DecodeZarrChunk(small, gz, "c"),
              StatusIs(absl::StatusCode::kDataLoss));
  ZarrArray b = Array("<f4", {4, 16}, ZarrCompressor::Id::kBlosc);
  const std::string bl = Testdata("numcodecs_blosc_lz4_f4.bin");
  EXPECT_THAT(DecodeZarrChunk(b, bl.substr(0, 20), "k"),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("k")));
  EXPECT_THAT(DecodeZarrChunk(b, "0123456789abcdef0123", "k"),
              StatusIs(absl::StatusCode::kDataLoss));
  ZarrArray raw = Array("<f4", {4, 16}, ZarrCompressor::Id::kNone);
  EXPECT_THAT(DecodeZarrChunk(raw, "abc", "k"),
              StatusIs(absl::StatusCode::kDataLoss, HasSubstr("3 bytes")));
}

TEST(ZarrChunkTest, FillValues) {
  ZarrArray a = Array("<f4", {3}, ZarrCompressor::Id::kNone);
  EXPECT_EQ(a.FillChunk(), std::string(12, '\0'));
  a.fill_value = 1.5;
  const std::string f = a.FillChunk();
  float x = 0;
  std::memcpy(&x, f.data() + 8, 4);
  EXPECT_EQ(x, 1.5f);
  ZarrArray i = Array("<i4", {2}, ZarrCompressor::Id::kNone);
  i.fill_value = -1;
  EXPECT_EQ(i.FillChunk(), std::string(8, '\xff'));
}

}  // namespace
}  // namespace mtmarl::data::vault
