// LibTorch must run on OpenBLAS: Debian's default netlib BLAS is ~10x slower.
// This test runs a GEMM through LibTorch, then checks which BLAS library the
// process actually mapped (resolving the libblas.so.3 alternatives symlink).
#include <torch/torch.h>

#include <filesystem>
#include <fstream>
#include <set>
#include <string>

#include "gtest/gtest.h"

namespace {

std::set<std::string> MappedBlasLibraries() {
  std::ifstream maps("/proc/self/maps");
  std::set<std::string> libs;
  std::string line;
  while (std::getline(maps, line)) {
    const auto slash = line.find('/');
    if (slash == std::string::npos) continue;
    const std::string path = line.substr(slash);
    if (path.find("blas") == std::string::npos) continue;
    std::error_code ec;
    const auto real = std::filesystem::canonical(path, ec);
    libs.insert(ec ? path : real.string());
  }
  return libs;
}

TEST(BlasTest, LibTorchUsesOpenBlas) {
  torch::manual_seed(0);
  const auto a = torch::randn({256, 256});
  const auto b = torch::randn({256, 256});
  const auto c = torch::mm(a, b);
  // Sanity: the GEMM is right (compare one entry with a dot product).
  EXPECT_NEAR(c[3][5].item<float>(), torch::dot(a[3], b.t()[5]).item<float>(),
              1e-3);

  const auto libs = MappedBlasLibraries();
  ASSERT_FALSE(libs.empty())
      << "no BLAS library is mapped into this LibTorch process";
  bool openblas = false;
  for (const auto& lib : libs) {
    EXPECT_EQ(lib.find("/blas/"), std::string::npos)
        << lib << " is the netlib reference BLAS; run deploy/install-deps.sh";
    openblas |= lib.find("openblas") != std::string::npos;
  }
  EXPECT_TRUE(openblas) << "no OpenBLAS among the mapped BLAS libraries";
}

}  // namespace
