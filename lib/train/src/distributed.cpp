#include "ragruss/train/distributed.h"

#include <netinet/in.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <torch/torch.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <torch/csrc/distributed/c10d/ProcessGroupGloo.hpp>
#include <torch/csrc/distributed/c10d/TCPStore.hpp>

#ifdef RAGRUSS_HAVE_NCCL
#include <c10/cuda/CUDAFunctions.h>

#include <torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp>
#endif

#include "ragruss/core/error.h"
#include "ragruss/core/log.h"

namespace ragruss::train {

namespace {
int env_int(const char* name, int fallback, int lo, int hi) {
  const char* v = std::getenv(name);
  if (!v || !*v) return fallback;
  char* end = nullptr;
  const long x = std::strtol(v, &end, 10);
  RAGRUSS_CHECK(end && *end == 0 && x >= lo && x <= hi,
                "environment variable " << name << "=" << v << ": expected an integer in [" << lo << ", " << hi << "]");
  return static_cast<int>(x);
}
}  // namespace

DistributedEnv DistributedEnv::from_environment() {
  DistributedEnv env;
  env.world_size = env_int("WORLD_SIZE", 1, 1, 1024);
  env.rank = env_int("RANK", 0, 0, env.world_size - 1);
  if (const char* a = std::getenv("MASTER_ADDR"); a && *a) env.master_addr = a;
  env.master_port = env_int("MASTER_PORT", env.master_port, 1, 65535);
  return env;
}

Backend parse_backend(const std::string& name, const std::string& key) {
  if (name == "auto") return Backend::kAuto;
  if (name == "gloo") return Backend::kGloo;
  if (name == "nccl") return Backend::kNccl;
  throw Error(key + ": unknown data-parallel backend \"" + name + "\" (expected auto, gloo or nccl)");
}

const char* backend_name(Backend backend) {
  switch (backend) {
    case Backend::kAuto:
      return "auto";
    case Backend::kGloo:
      return "gloo";
    case Backend::kNccl:
      return "nccl";
  }
  return "?";
}

bool nccl_available() {
#ifdef RAGRUSS_HAVE_NCCL
  return true;
#else
  return false;
#endif
}

Backend resolve_backend(Backend requested, bool tensors_on_cuda) {
  switch (requested) {
    case Backend::kAuto:
      return tensors_on_cuda && nccl_available() ? Backend::kNccl : Backend::kGloo;
    case Backend::kGloo:
      return Backend::kGloo;
    case Backend::kNccl:
      RAGRUSS_CHECK(nccl_available(),
                    "backend: nccl was requested but this build has no NCCL (libtorch without CUDA); use gloo or auto");
      RAGRUSS_CHECK(tensors_on_cuda,
                    "backend: nccl needs the training tensors on CUDA, they are on the CPU; use gloo or auto");
      return Backend::kNccl;
  }
  return Backend::kGloo;
}

struct ProcessGroup::Impl {
  c10::intrusive_ptr<c10d::Store> store;
  c10::intrusive_ptr<c10d::ProcessGroup> group;  // ProcessGroupGloo or ProcessGroupNCCL
};

ProcessGroup::ProcessGroup(const DistributedEnv& env, const ProcessGroupOptions& options)
    : env_(env), backend_(resolve_backend(options.backend, options.cuda)), impl_(std::make_unique<Impl>()) {
  if (!env.enabled()) return;
  try {
    c10d::TCPStoreOptions opts;
    opts.port = static_cast<std::uint16_t>(env.master_port);
    opts.isServer = env.rank == 0;
    opts.numWorkers = env.world_size;
    opts.waitWorkers = true;
    opts.timeout = std::chrono::seconds(120);
    impl_->store = c10::make_intrusive<c10d::TCPStore>(env.master_addr, opts);
    if (backend_ == Backend::kGloo) {
      auto o = c10d::ProcessGroupGloo::Options::create();
      o->devices.push_back(c10d::ProcessGroupGloo::createDeviceForHostname(env.master_addr));
      o->timeout = std::chrono::seconds(120);
      impl_->group = c10::make_intrusive<c10d::ProcessGroupGloo>(impl_->store, env.rank, env.world_size, o);
    } else {
#ifdef RAGRUSS_HAVE_NCCL
      // Communicators are created lazily on the device of the first collective's tensors; pin this
      // rank's device first so ranks sharing a host do not all land on device 0.
      if (options.cuda_device >= 0) c10::cuda::set_device(static_cast<c10::DeviceIndex>(options.cuda_device));
      auto o = c10d::ProcessGroupNCCL::Options::create();
      o->timeout = std::chrono::seconds(120);
      impl_->group = c10::make_intrusive<c10d::ProcessGroupNCCL>(impl_->store, env.rank, env.world_size, o);
#endif
    }
  } catch (const std::exception& e) {
    throw Error("starting data-parallel group (" + std::string(backend_name(backend_)) + ", rank " +
                std::to_string(env.rank) + " of " + std::to_string(env.world_size) + " at " + env.master_addr + ":" +
                std::to_string(env.master_port) + "): " + e.what());
  }
  RAGRUSS_LOG(info,
              "data-parallel rank " << env.rank << " of " << env.world_size << " (" << backend_name(backend_) << ")");
}

ProcessGroup::~ProcessGroup() = default;

void ProcessGroup::allreduce_mean(std::vector<at::Tensor>& tensors) {
  if (!env_.enabled() || tensors.empty()) return;
  // One flat fp32 buffer (on the tensors' device): one collective per step, and bf16 is not reduced by Gloo.
  std::vector<at::Tensor> flat_parts;
  for (auto& t : tensors) flat_parts.push_back(t.detach().to(at::kFloat).reshape({-1}));
  std::vector<at::Tensor> buffer{at::cat(flat_parts)};
  impl_->group->allreduce(buffer)->wait();
  buffer[0].div_(env_.world_size);
  std::int64_t offset = 0;
  for (auto& t : tensors) {
    const auto n = t.numel();
    t.detach().copy_(buffer[0].narrow(0, offset, n).view(t.sizes()));
    offset += n;
  }
}

void ProcessGroup::broadcast(std::vector<at::Tensor>& tensors, int root) {
  if (!env_.enabled()) return;
  for (auto& t : tensors) {
    std::vector<at::Tensor> one{t.detach().to(at::kFloat).contiguous()};
    c10d::BroadcastOptions o;
    o.rootRank = root;
    impl_->group->broadcast(one, o)->wait();
    t.detach().copy_(one[0]);
  }
}

void ProcessGroup::barrier() {
  if (!env_.enabled()) return;
  impl_->group->barrier()->wait();
}

namespace {
int free_port() {
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  RAGRUSS_CHECK(fd >= 0, "launch: cannot open a socket to find a free port");
  sockaddr_in addr{};
  addr.sin_family = AF_INET;
  addr.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  addr.sin_port = 0;
  socklen_t len = sizeof addr;
  int port = 0;
  if (::bind(fd, reinterpret_cast<sockaddr*>(&addr), sizeof addr) == 0 &&
      ::getsockname(fd, reinterpret_cast<sockaddr*>(&addr), &len) == 0)
    port = ntohs(addr.sin_port);
  ::close(fd);
  RAGRUSS_CHECK(port > 0, "launch: cannot find a free port on 127.0.0.1");
  return port;
}
}  // namespace

int launch_local(int nproc, const std::vector<std::string>& args) {
  RAGRUSS_CHECK(nproc >= 1 && nproc <= 64, "launch: --nproc must be in [1, 64], got " << nproc);
  RAGRUSS_CHECK(!args.empty(), "launch: no command given (usage: ragruss launch --nproc N -- <command> [options])");
  const int port = free_port();
  char exe[4096];
  const ssize_t n = ::readlink("/proc/self/exe", exe, sizeof exe - 1);
  RAGRUSS_CHECK(n > 0, "launch: cannot find the ragruss executable");
  exe[n] = 0;
  std::vector<pid_t> children;
  for (int rank = 0; rank < nproc; ++rank) {
    const pid_t pid = ::fork();
    RAGRUSS_CHECK(pid >= 0, "launch: fork failed");
    if (pid == 0) {
      ::setenv("RANK", std::to_string(rank).c_str(), 1);
      ::setenv("LOCAL_RANK", std::to_string(rank).c_str(), 1);
      ::setenv("WORLD_SIZE", std::to_string(nproc).c_str(), 1);
      ::setenv("MASTER_ADDR", "127.0.0.1", 1);
      ::setenv("MASTER_PORT", std::to_string(port).c_str(), 1);
      std::vector<char*> argv;
      argv.push_back(exe);
      for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
      argv.push_back(nullptr);
      ::execv(exe, argv.data());
      ::_exit(127);
    }
    children.push_back(pid);
  }
  int result = 0;
  for (std::size_t done = 0; done < children.size(); ++done) {
    int status = 0;
    const pid_t pid = ::wait(&status);
    const int code = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    if (code != 0 && result == 0) {
      result = code;
      RAGRUSS_LOG(error, "launch: process " << pid << " exited with " << code << "; stopping the others");
      for (pid_t c : children)
        if (c != pid) ::kill(c, SIGTERM);
    }
  }
  return result;
}

}  // namespace ragruss::train
