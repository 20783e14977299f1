# mtmarl_sweep: sweep-file parser/expander (used by mtcoord and mtctl).
find_package(yaml-cpp REQUIRED)

if(TARGET mtmarl_envs)
  set(MTMARL_SWEEP_CATALOG registry_catalog.cc)
  set(MTMARL_SWEEP_CATALOG_DEPS mtmarl_envs)
else()
  set(MTMARL_SWEEP_CATALOG no_registry_catalog.cc)
  set(MTMARL_SWEEP_CATALOG_DEPS)
endif()

mtmarl_cc_library(NAME mtmarl_sweep
  SRCS sweep.cc sweep_parse.cc sweep_expand.cc sweep_import.cc sweep_scale.cc sweep_tasks.cc task_catalog.cc
       yaml_limits.cc ${MTMARL_SWEEP_CATALOG}
  HDRS sweep.h sweep_parse.h sweep_parser.h task_catalog.h yaml_limits.h
  DEPS mtmarl_common mtmarl_jobspec mtmarl_coverage mtmarl_sha256 yaml-cpp nlohmann_json::nlohmann_json absl::status
       absl::statusor absl::strings ${MTMARL_SWEEP_CATALOG_DEPS})

mtmarl_cc_test(NAME sweep_test SRCS sweep_test.cc DEPS mtmarl_sweep LABELS unit)
mtmarl_cc_test(NAME sweep_import_test SRCS sweep_import_test.cc DEPS mtmarl_sweep LABELS unit)
mtmarl_cc_test(NAME sweep_scale_test SRCS sweep_scale_test.cc DEPS mtmarl_sweep LABELS unit)
mtmarl_cc_test(NAME yaml_limits_test SRCS yaml_limits_test.cc DEPS mtmarl_sweep LABELS unit)
