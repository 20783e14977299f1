#include <string>

#include "gtest/gtest.h"
#include "mtmarl/v1/coordinator.grpc.pb.h"
#include "mtmarl/v1/coordinator.pb.h"

namespace {

TEST(ProtoTest, GeneratedMessagesRoundTrip) {
  mtmarl::v1::ServerInfo info;
  info.set_version("0.1.0");
  info.set_api_version("mtmarl.v1");
  info.set_uptime_seconds(12);
  std::string wire;
  ASSERT_TRUE(info.SerializeToString(&wire));
  mtmarl::v1::ServerInfo parsed;
  ASSERT_TRUE(parsed.ParseFromString(wire));
  EXPECT_EQ(parsed.version(), "0.1.0");
  EXPECT_EQ(parsed.uptime_seconds(), 12);
  // The service descriptor is generated and names its RPCs.
  EXPECT_STREQ(mtmarl::v1::Coordinator::service_full_name(),
               "mtmarl.v1.Coordinator");
  const auto* service =
      mtmarl::v1::ServerInfo::descriptor()->file()->FindServiceByName(
          "Coordinator");
  ASSERT_NE(service, nullptr);
  EXPECT_NE(service->FindMethodByName("GetServerInfo"), nullptr);
}

}  // namespace
