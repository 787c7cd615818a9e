#pragma once
// Data-parallel training across processes with c10d: Gloo on CPU, NCCL for CUDA tensors where the
// libtorch build has CUDA (compiled in only then: RAGRUSS_HAVE_NCCL). Configured as torchrun does, from
// RANK, WORLD_SIZE, MASTER_ADDR and MASTER_PORT; `ragruss launch --nproc N -- ...` sets them.
// With WORLD_SIZE unset or 1 every call is a no-op, so single-process code paths stay identical.
#include <ATen/core/Tensor.h>

#include <memory>
#include <string>
#include <vector>

namespace ragruss::train {

struct DistributedEnv {
  int rank = 0;                           // this process, [0, world_size)
  int world_size = 1;                     // processes, >= 1
  std::string master_addr = "127.0.0.1";  // rendezvous host (rank 0 serves the store)
  int master_port = 29500;                // rendezvous port
  // Reads the torchrun variables; malformed values are a clear error.
  static DistributedEnv from_environment();
  bool enabled() const { return world_size > 1; }
  bool is_main() const { return rank == 0; }
};

enum class Backend { kAuto, kGloo, kNccl };
// "auto" | "gloo" | "nccl"; anything else is a clear error naming `key` (the config key).
Backend parse_backend(const std::string& name, const std::string& key = "backend");
const char* backend_name(Backend backend);
// True when this build has the c10d NCCL backend (libtorch built with CUDA, ProcessGroupNCCL.hpp found).
bool nccl_available();
// auto: nccl when the tensors are on CUDA and the build has NCCL, else gloo. nccl on a build without
// it, or for CPU tensors, is a clear one-line error.
Backend resolve_backend(Backend requested, bool tensors_on_cuda);

struct ProcessGroupOptions {
  Backend backend = Backend::kAuto;  // auto | gloo | nccl (config key `backend`)
  bool cuda = false;                 // the tensors given to the collectives live on CUDA
  int cuda_device = -1;              // this rank's CUDA device for NCCL; -1 = the current device
};

class ProcessGroup {
 public:
  // Resolves the backend even for a single process, so a config that cannot run fails at once.
  explicit ProcessGroup(const DistributedEnv& env, const ProcessGroupOptions& options = {});
  ~ProcessGroup();
  ProcessGroup(const ProcessGroup&) = delete;
  ProcessGroup& operator=(const ProcessGroup&) = delete;

  const DistributedEnv& env() const { return env_; }
  Backend backend() const { return backend_; }  // kGloo or kNccl (resolved)
  // In place: every tensor becomes the mean over processes (reduced in fp32).
  void allreduce_mean(std::vector<at::Tensor>& tensors);
  // In place: every tensor takes root's values.
  void broadcast(std::vector<at::Tensor>& tensors, int root = 0);
  void barrier();

 private:
  struct Impl;
  DistributedEnv env_;
  Backend backend_ = Backend::kGloo;
  std::unique_ptr<Impl> impl_;
};

// Runs `args` (argv of a ragruss command) as `nproc` processes of this executable with the
// torchrun variables set on 127.0.0.1 and a free port; returns the first non-zero exit code.
int launch_local(int nproc, const std::vector<std::string>& args);

}  // namespace ragruss::train
