# jobspec/: the job vocabulary (torch-free, below server/ and worker/): the
# collect, model, algorithm, training and eval configs with one set of key
# names and defaults, their JSON form and validation, the sweep-file key
# table, and the one YAML -> JSON conversion.
find_package(yaml-cpp REQUIRED)
mtmarl_cc_library(NAME mtmarl_jobspec
  SRCS key_error.cc yaml_json.cc model_config.cc algo_config.cc train_config.cc
       sweep_keys.cc legacy_keys.cc collect_spec.cc eval_spec.cc
  HDRS key_error.h yaml_json.h model_config.h algo_config.h train_config.h
       sweep_keys.h legacy_keys.h collect_spec.h eval_spec.h
  DEPS mtmarl_common yaml-cpp absl::status absl::statusor absl::strings
       absl::cord nlohmann_json::nlohmann_json)
mtmarl_cc_test(NAME jobspec_test SRCS jobspec_test.cc DEPS mtmarl_jobspec)
