# envs/connector/: Jumanji Connector, its scripted expert and the 21 paper
# tasks. See docs/envs-connector.md ('Behaviour', 'Expert').
set(_connector_deps mtmarl_envs_core mtmarl_common absl::status absl::statusor absl::strings
    absl::span nlohmann_json::nlohmann_json)

mtmarl_cc_library(NAME mtmarl_envs_connector
  SRCS connector_env.cc connector_expert.cc connector_tasks.cc
  HDRS connector_env.h connector_expert.h connector_tasks.h
  DEPS ${_connector_deps})

mtmarl_cc_test(NAME connector_env_test SRCS connector_env_test.cc DEPS mtmarl_envs_connector)
mtmarl_cc_test(NAME connector_expert_test SRCS connector_expert_test.cc DEPS mtmarl_envs_connector)
mtmarl_cc_test(NAME connector_tasks_test SRCS connector_tasks_test.cc DEPS mtmarl_envs_connector)

find_package(CLI11 REQUIRED)
mtmarl_cc_binary(NAME connector_eval SRCS connector_eval_main.cc
  DEPS mtmarl_envs_connector CLI11::CLI11 absl::strings)
