# mtenv: command-line access to every registered task (list, describe, reset,
# step, rollout, render incl. GIF, expert-table).
find_package(CLI11 REQUIRED)
find_package(GIF REQUIRED)

mtmarl_cc_library(NAME mtmarl_envs_gif
  SRCS gif_writer.cc
  HDRS gif_writer.h
  DEPS mtmarl_envs_core GIF::GIF absl::status absl::strings)

mtmarl_cc_binary(NAME mtenv
  SRCS mtenv.cc
  DEPS mtmarl_envs mtmarl_envs_gif mtmarl_common CLI11::CLI11 absl::strings absl::str_format)

mtmarl_cc_test(NAME mtenv_cli_test SRCS mtenv_cli_test.cc DEPS mtmarl_envs
  LABELS integration NEEDS mtenv)
# Every example of docs/scenario-json*.md, run and checked against its shown
# output (docs/scenario-json.md, 'The examples are tested').
mtmarl_cc_test(NAME scenario_docs_test SRCS scenario_docs_test.cc DEPS mtmarl_common
  LABELS integration NEEDS mtenv)
