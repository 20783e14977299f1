// mtworker: leases jobs from an mtmarl coordinator and runs them
// (worker/process/worker.h). docs/local-cluster.md describes the flags.
//
//   mtworker --coordinator 127.0.0.1:7070 --queue cpu --cache-dir
//   /var/cache/mtworker mtworker --coordinator host:7070 --queue gpu --device
//   auto --token-file /etc/mtmarl/token
//
// SIGTERM / SIGINT: finish gracefully (checkpoint, report PREEMPTED, exit 0).
#include <signal.h>

#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <thread>

#include "CLI/CLI.hpp"
#include "common/logging.h"
#include "common/provenance.h"
#include "google/protobuf/stubs/common.h"
#include "grpcpp/grpcpp.h"
#include "rpc/resolve.h"
#include "worker/process/runners.h"
#include "worker/process/worker.h"
#include "worker/runtime/allocator.h"

// The training core's LibTorch, when this mtworker links it.
#if __has_include("torch/version.h")
#include "torch/version.h"
#endif

namespace {

namespace v1 = ::mtmarl::v1;

// Devices and the device jobs use. `--device auto` without a CUDA-capable
// LibTorch / device trains on the CPU and says so; `--device cuda` without
// one is refused (false, *note says why): a worker meant to train on a GPU
// must not run for hours at CPU speed.
bool ChooseDevice(const std::string& requested,
                  std::vector<v1::Device>* devices, std::string* effective,
                  std::string* note) {
  v1::Device cpu;
  cpu.set_kind("cpu");
  cpu.set_name("host CPU");
  cpu.set_memory_bytes(0);
  devices->push_back(cpu);
  const bool cuda_available = mtmarl::worker::CudaAvailable();
  if (requested == "cuda" && !cuda_available) {
    *note =
        "--device cuda: no CUDA device is usable (this mtworker's LibTorch is "
        "CPU-only, or no GPU / driver is visible); run it on a GPU node with "
        "a CUDA LibTorch build (docs/deploy.md \"CUDA image\"), or pass "
        "--device auto (falls back to the CPU) or --device cpu";
    return false;
  }
  if ((requested == "cuda" || requested == "auto") && cuda_available) {
    v1::Device gpu;
    gpu.set_kind("cuda");
    gpu.set_name("cuda:0");
    devices->push_back(gpu);
    *effective = "cuda";
    return true;
  }
  *effective = "cpu";
  if (requested == "auto")
    *note = "no CUDA device (or CPU-only LibTorch): jobs run on the CPU";
  return true;
}

}  // namespace

int main(int argc, char** argv) {
  // Keep LibTorch's large blocks in the heap (worker/runtime/allocator.h).
  if (absl::Status s = mtmarl::ConfigureAllocator(); !s.ok())
    std::fprintf(stderr, "warning: %s\n", s.ToString().c_str());
  mtmarl::worker::WorkerConfig config;
  std::string queue = "cpu", token_file;
  CLI::App app{
      "mtworker: runs collect / train / eval jobs leased from an mtmarl "
      "coordinator"};
  mtmarl::AddLibraryVersion("gRPC", grpc::Version());
  mtmarl::AddLibraryVersion(
      "protobuf",
      google::protobuf::internal::VersionString(GOOGLE_PROTOBUF_VERSION));
#ifdef TORCH_VERSION
  mtmarl::AddLibraryVersion("LibTorch", TORCH_VERSION);
#endif
  app.set_version_flag("--version",
                       [] { return mtmarl::VersionText("mtworker"); });
  app.add_option("--coordinator", config.coordinator, "coordinator HOST:PORT")
      ->envname("MTCTL_COORDINATOR")
      ->required();
  app.add_option("--queue", queue, "gpu, cpu, or gpu,cpu (preference order)");
  app.add_option("--slots", config.slots, "jobs run concurrently (default 1)");
  app.add_option("--device", config.device, "auto, cpu or cuda (default auto)")
      ->check(CLI::IsMember({"auto", "cpu", "cuda"}));
  app.add_option("--token-file", token_file,
                 "bearer token file (or $MTCTL_TOKEN)");
  app.add_option("--tls-ca", config.tls_ca_file,
                 "CA certificate (PEM) of the coordinator");
  app.add_option("--cache-dir", config.cache_dir,
                 "artifact cache and work dirs")
      ->required();
  app.add_option("--name", config.name, "worker id (default <host>-<pid>)");
  app.add_option("--threads", config.threads,
                 "threads per job (collect/eval; default 1)");
  app.add_option("--preempt-window", config.preempt_window_s,
                 "seconds to checkpoint after SIGTERM (default 90)");
  app.add_option("--idle-wait-ms", config.idle_wait_ms,
                 "long-poll hold when idle (default 20000)");
  app.footer(
      "Example: mtworker --coordinator 127.0.0.1:7070 --queue cpu --cache-dir "
      "~/.cache/mtworker");
  CLI11_PARSE(app, argc, argv);
  config.queues.clear();
  for (size_t start = 0; start <= queue.size();) {
    const size_t comma = queue.find(',', start);
    const std::string q = queue.substr(
        start, comma == std::string::npos ? std::string::npos : comma - start);
    if (!q.empty()) config.queues.push_back(q);
    if (comma == std::string::npos) break;
    start = comma + 1;
  }
  auto token = mtmarl::rpc::ResolveToken(token_file);
  if (!token.ok()) {
    std::cerr << "mtworker: " << token.status().message() << "\n";
    return 1;
  }
  config.token = *token;
  mtmarl::SetLogComponent(config.name.empty() ? "mtworker" : config.name);

  // Block the shutdown signals in every thread; one thread waits for them.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);

  std::vector<v1::Device> devices;
  std::string effective, note;
  if (!ChooseDevice(config.device, &devices, &effective, &note)) {
    std::cerr << "mtworker: " << note << "\n";
    return 2;
  }
  auto worker =
      mtmarl::worker::Worker::Create(config, mtmarl::worker::MakeRunners());
  if (!worker.ok()) {
    std::cerr << "mtworker: " << worker.status().message() << "\n";
    return 1;
  }
  if (!note.empty()) MT_LOG(WARNING) << note;
  (*worker)->SetDevices(devices, effective);

  std::thread signal_thread([&] {
    int sig = 0;
    sigwait(&signals, &sig);
    MT_LOG(INFO) << "signal " << sig
                 << ": finishing gracefully (preemption window "
                 << config.preempt_window_s << " s)";
    (*worker)->RequestShutdown();
  });
  signal_thread.detach();
  absl::Status s = (*worker)->Run();
  if (!s.ok()) {
    std::cerr << "mtworker: " << s.message() << "\n";
    return 1;
  }
  return 0;
}
