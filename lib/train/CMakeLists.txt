ragruss_add_module(train TORCH PCH DEPS ragruss::core ragruss::compat nlohmann_json::nlohmann_json)

# NCCL backend: only when libtorch was built with CUDA (its torch_cuda target exists) and ships the
# c10d NCCL header. Debian's libtorch is CPU-only, so there this stays OFF and backend nccl is a clear
# error at run time.
set(RAGRUSS_HAVE_NCCL OFF)
if(TARGET torch_cuda)
  find_path(RAGRUSS_C10D_NCCL_INCLUDE torch/csrc/distributed/c10d/ProcessGroupNCCL.hpp
            PATHS ${TORCH_INCLUDE_DIRS} NO_DEFAULT_PATH)
  if(RAGRUSS_C10D_NCCL_INCLUDE)
    set(RAGRUSS_HAVE_NCCL ON)
  endif()
endif()
if(RAGRUSS_HAVE_NCCL)
  # USE_C10D_NCCL guards the body of ProcessGroupNCCL.hpp (torch_cuda usually exports it already).
  target_compile_definitions(ragruss_train PRIVATE RAGRUSS_HAVE_NCCL=1 USE_C10D_NCCL)
endif()
message(STATUS "ragruss train: c10d NCCL backend ${RAGRUSS_HAVE_NCCL}")
