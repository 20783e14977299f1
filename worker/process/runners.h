// File: worker/process/runners.h
//
// The job runners mtworker registers, one per job kind (payloads in
// docs/coordinator.md "Job payloads"):
//   collect  CollectDataset (worker/data) into the job's work dir, resumable
//            across attempts; uploads the dataset as one deterministic tar
//            artifact "dataset"; summary carries the reference return.
//   train    (needs the training core, worker/train) — see MakeRunners.
//   eval     (needs the evaluator, worker/eval) — see MakeRunners.
// A kind whose library is not built is left out, and the worker does not
// advertise it. Runners are stateless and thread-safe.
#ifndef MTMARL_WORKER_PROCESS_RUNNERS_H_
#define MTMARL_WORKER_PROCESS_RUNNERS_H_

#include <map>
#include <string>

#include "worker/process/worker.h"

namespace mtmarl::worker {

// The runners this build supports.
std::map<mtmarl::v1::JobKind, JobRunner> MakeRunners();

// Full task name from a payload: "lbf" + "8x8-2p-2f" -> "lbf/8x8-2p-2f".
std::string FullTaskName(const std::string& env, const std::string& task);

JobOutcome RunCollect(JobContext& ctx);
// With the training core (torch_runners.cc): RunTraining with the
// job's datasets, checkpoints committed as they appear (best with its score,
// latest without), resume from the committed checkpoint of the lease; and
// EvaluateCheckpoint on the payload's tasks with per-task reference returns.
JobOutcome RunTrain(JobContext& ctx);
JobOutcome RunEval(JobContext& ctx);

// Whether jobs can use CUDA (a CUDA-capable LibTorch and a device).
bool CudaAvailable();

}  // namespace mtmarl::worker

#endif  // MTMARL_WORKER_PROCESS_RUNNERS_H_
