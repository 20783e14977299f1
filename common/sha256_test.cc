#include "common/sha256.h"

#include <string>

#include "common/file_util.h"
#include "common/status_matchers.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace mtmarl {
namespace {

// FIPS 180-2 appendix B test vectors.
TEST(Sha256Test, KnownVectors) {
  EXPECT_EQ(Sha256Hex(""),
            "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_EQ(Sha256Hex("abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(ShortHash("abc", 8), "ba7816bf");
  EXPECT_TRUE(IsValidDigest(ArtifactDigest("abc")));
  EXPECT_FALSE(IsValidDigest("sha256:abc"));
  EXPECT_FALSE(IsValidDigest("sha256:" + std::string(64, 'A')));
  Sha256Hasher h;
  h.Update("a");
  h.Update("bc");
  EXPECT_EQ(h.FinishHex(), Sha256Hex("abc"));
}

TEST(Sha256Test, FileDigestStreamsPastOneBlock) {
  ASSERT_OK_AND_ASSIGN(std::string dir, MakeTempDir("sha256_test"));
  std::string data((1 << 20) + 123, '\0');
  for (size_t i = 0; i < data.size(); ++i) data[i] = static_cast<char>(i % 251);
  ASSERT_OK(WriteFileAtomic(dir + "/f", data));
  int64_t size = 0;
  ASSERT_OK_AND_ASSIGN(std::string digest,
                       FileArtifactDigest(dir + "/f", &size));
  EXPECT_EQ(digest, ArtifactDigest(data));
  EXPECT_EQ(size, static_cast<int64_t>(data.size()));
  EXPECT_EQ(FileArtifactDigest(dir + "/missing").status().code(),
            absl::StatusCode::kNotFound);
  ASSERT_OK(RemoveAll(dir));
}

}  // namespace
}  // namespace mtmarl
