# worker/: process settings for the programs that train (runtime/), datasets (data/), the LibTorch training core (model/, algos/,
# train/, eval/) and the mtworker process. Subfolders are added as they exist;
# the LibTorch ones only when MTMARL_WITH_TORCH is on.
set(MTMARL_WORKER_DIRS runtime data)
if(MTMARL_WITH_TORCH)
  list(APPEND MTMARL_WORKER_DIRS model algos checkpoint train eval cli)
  if(NOT MTMARL_TRAINING_CORE_ONLY)
    list(APPEND MTMARL_WORKER_DIRS process)
  endif()
endif()
foreach(dir ${MTMARL_WORKER_DIRS})
  if(EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/${dir}/CMakeLists.txt)
    add_subdirectory(${dir})
  endif()
endforeach()
