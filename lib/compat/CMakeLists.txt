# Header-only: the one place where code differs between libtorch 1.13 (Debian) and 2.x (torch.h),
# the CPU features that decide which kernels are fast (cpu.h), and the matmul precision (precision.h).
add_library(ragruss_compat INTERFACE)
add_library(ragruss::compat ALIAS ragruss_compat)
target_include_directories(ragruss_compat INTERFACE ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(ragruss_compat INTERFACE ragruss::core ${TORCH_LIBRARIES})
