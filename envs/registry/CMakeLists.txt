# mtmarl_envs: the task registry joining every env family present in the tree.
# Families land independently; each one found is linked and announced to
# registry.cc with MTMARL_HAVE_<FAMILY>.
mtmarl_cc_library(NAME mtmarl_envs
  SRCS registry.cc scenario_env.cc
  HDRS registry.h scenario_env.h
  DEPS mtmarl_envs_core mtmarl_common absl::strings)
set(built_families "")
foreach(family lbf rware connector smax)
  if(TARGET mtmarl_envs_${family})
    string(TOUPPER ${family} FAMILY_UPPER)
    target_link_libraries(mtmarl_envs PUBLIC mtmarl_envs_${family})
    target_compile_definitions(mtmarl_envs PRIVATE MTMARL_HAVE_${FAMILY_UPPER})
    list(APPEND built_families ${family})
  endif()
endforeach()
# The tests learn from CMake, not from the registry, which families this build
# has (MTMARL_BUILT_FAMILIES="lbf,rware,..."), so an empty or partial registry
# in a build with the families fails instead of skipping.
string(JOIN "," built_families_csv ${built_families})

mtmarl_cc_test(NAME registry_test SRCS registry_test.cc DEPS mtmarl_envs)
mtmarl_cc_test(NAME scenario_env_test SRCS scenario_env_test.cc DEPS mtmarl_envs)
# The generic conformance suite over every registered task.
mtmarl_cc_test(NAME conformance_test SRCS conformance_test.cc DEPS mtmarl_envs TIMEOUT 900)
foreach(test registry_test conformance_test)
  if(TARGET ${test})
    target_compile_definitions(${test} PRIVATE MTMARL_BUILT_FAMILIES="${built_families_csv}")
  endif()
endforeach()

# Fixed trajectories and their digests (env_bench --digest and the stored
# digests in testdata/, checked by trajectory_digest_test; docs/envs.md).
mtmarl_cc_library(NAME mtmarl_envs_digest
  SRCS trajectory_digest.cc
  HDRS trajectory_digest.h
  DEPS mtmarl_envs absl::strings absl::str_format absl::status absl::statusor)
mtmarl_cc_test(NAME trajectory_digest_test SRCS trajectory_digest_test.cc
  DEPS mtmarl_envs_digest)
