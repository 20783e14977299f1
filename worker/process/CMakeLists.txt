# worker/process: mtworker, the process that leases jobs from the coordinator
# and runs them with the datasets library (collect) and, when built, the
# LibTorch training core (train / eval). It talks to the coordinator through
# rpc/ (mtmarl_rpc) and includes nothing of client/ or server/.
if(TARGET mtmarl_proto AND TARGET mtmarl_data)
  find_package(CLI11 REQUIRED)
  mtmarl_cc_library(NAME mtmarl_worker_process
    SRCS worker.cc cache.cc
    HDRS worker.h cache.h
    DEPS mtmarl_common mtmarl_provenance mtmarl_rpc mtmarl_proto nlohmann_json::nlohmann_json
         Threads::Threads)
  if(TARGET mtmarl_train AND TARGET mtmarl_eval)
    # Train + eval runners: mtworker links LibTorch.
    mtmarl_cc_binary(NAME mtworker TORCH SRCS main.cc runners.cc torch_runners.cc
      DEPS mtmarl_worker_process mtmarl_worker_runtime mtmarl_jobspec mtmarl_data mtmarl_train mtmarl_eval
           CLI11::CLI11)
    set_property(GLOBAL PROPERTY MTMARL_WORKER_RUNS_TRAIN ON)
  else()
    mtmarl_cc_binary(NAME mtworker SRCS main.cc runners.cc collect_only_runners.cc
      DEPS mtmarl_worker_process mtmarl_worker_runtime mtmarl_jobspec mtmarl_data
           CLI11::CLI11)
  endif()
endif()
