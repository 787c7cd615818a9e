# ragruss_add_module(NAME [TORCH] [PCH] DEPS <targets...> PRIVATE_DEPS <targets...>)
#   Builds lib/<NAME>/src/*.cpp into ragruss_<NAME> (alias ragruss::<NAME>) with public headers in
#   lib/<NAME>/include. TORCH links libtorch publicly; PCH adds the shared torch precompiled header.
function(ragruss_add_module name)
  cmake_parse_arguments(M "TORCH;PCH" "" "DEPS;PRIVATE_DEPS" ${ARGN})
  file(GLOB _srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/src/*.cpp)
  if(NOT _srcs)
    message(FATAL_ERROR "module ${name}: no sources in ${CMAKE_CURRENT_SOURCE_DIR}/src")
  endif()
  add_library(ragruss_${name} STATIC ${_srcs})
  add_library(ragruss::${name} ALIAS ragruss_${name})
  target_include_directories(ragruss_${name} PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
  target_link_libraries(ragruss_${name} PUBLIC ${M_DEPS} PRIVATE ${M_PRIVATE_DEPS})
  target_compile_options(ragruss_${name} PRIVATE -Wall -Wextra -Wno-unused-parameter)
  if(M_TORCH)
    target_link_libraries(ragruss_${name} PUBLIC ${TORCH_LIBRARIES})
  endif()
  if(M_PCH)
    ragruss_torch_pch(ragruss_${name})
  endif()
  set_property(GLOBAL APPEND PROPERTY RAGRUSS_MODULES ragruss_${name})
endfunction()

# Shared precompiled header for torch-heavy targets: built once, reused. Its owner is a target of its
# own (one empty source, the modules' flags), so a module waits for the header only, not for the first
# module configured (ragruss_bundle, which links every torch module: building checkpoint_test alone,
# as `make test-asan` does, would otherwise build them all).
function(ragruss_torch_pch target)
  if(NOT TARGET ragruss_torch_pch)
    add_library(ragruss_torch_pch STATIC ${PROJECT_SOURCE_DIR}/cmake/torch_pch.cpp)
    target_link_libraries(ragruss_torch_pch PRIVATE ${TORCH_LIBRARIES})
    target_compile_options(ragruss_torch_pch PRIVATE -Wall -Wextra -Wno-unused-parameter)
    target_precompile_headers(ragruss_torch_pch PRIVATE <torch/torch.h>)
  endif()
  target_precompile_headers(${target} REUSE_FROM ragruss_torch_pch)
endfunction()

# ragruss_add_test(NAME SOURCES <files...> DEPS <targets...> [LABELS unit|slow] [TIMEOUT s])
function(ragruss_add_test name)
  cmake_parse_arguments(T "" "TIMEOUT" "SOURCES;DEPS;LABELS" ${ARGN})
  add_executable(${name} ${T_SOURCES})
  target_link_libraries(${name} PRIVATE ${T_DEPS} ragruss_test_main)
  if(NOT T_LABELS)
    set(T_LABELS unit)
  endif()
  if(NOT T_TIMEOUT)
    set(T_TIMEOUT 300)
  endif()
  add_test(NAME ${name} COMMAND ${name})
  # ctest -j runs libtorch tests side by side: OpenMP threads that spin while waiting slow two such
  # processes on 2 cores down ~15x (measured on the tiny LLaMA's training step), passive ones do not.
  set_tests_properties(${name} PROPERTIES LABELS "${T_LABELS}" TIMEOUT ${T_TIMEOUT}
    ENVIRONMENT "RAGRUSS_SOURCE_DIR=${PROJECT_SOURCE_DIR};RAGRUSS_BINARY=$<TARGET_FILE:ragruss>;OMP_WAIT_POLICY=PASSIVE")
endfunction()

# ragruss_add_benchmark(NAME SOURCES <files...> DEPS <targets...>)
function(ragruss_add_benchmark name)
  cmake_parse_arguments(B "" "" "SOURCES;DEPS" ${ARGN})
  add_executable(${name} ${B_SOURCES})
  target_link_libraries(${name} PRIVATE ${B_DEPS} benchmark::benchmark)
  set_property(GLOBAL APPEND PROPERTY RAGRUSS_BENCHMARKS ${name})
endfunction()
