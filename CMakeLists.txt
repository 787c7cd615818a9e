cmake_minimum_required(VERSION 3.20)
project(ragruss VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(RAGRUSS_BUILD_TESTS "Build the GoogleTest suite" ON)
option(RAGRUSS_BUILD_BENCHMARKS "Build the Google Benchmark programs" ON)
# `make fuzz`: clang with libFuzzer; every target compiled with ASan + UBSan (and fuzzer coverage),
# tests/fuzz builds <name>_fuzz binaries instead of the corpus replay tests.
option(RAGRUSS_FUZZ "Build the libFuzzer targets (clang; ASan + UBSan)" OFF)
if(RAGRUSS_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "RAGRUSS_FUZZ needs clang (cmake -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_C_COMPILER=clang)")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined
                      -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=address,undefined)
endif()

# `make test-asan`: gcc or clang with AddressSanitizer + UBSan in a separate build folder (build-asan);
# the tests then run under the suppressions of tests/sanitizers/ (third-party libraries only).
option(RAGRUSS_SANITIZE "Build everything with -fsanitize=address,undefined" OFF)
if(RAGRUSS_SANITIZE AND NOT RAGRUSS_FUZZ)
  add_compile_options(-fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(RagrussModule)
include(RagrussDependencies)
include(RagrussVersion)

# Modules (lib/<module>/CMakeLists.txt). Link order is resolved by CMake; declaring dependencies
# inside each module keeps the graph in one place per module.
file(GLOB _ragruss_module_dirs LIST_DIRECTORIES true CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/lib/*)
list(SORT _ragruss_module_dirs)
foreach(_dir IN LISTS _ragruss_module_dirs)
  if(EXISTS ${_dir}/CMakeLists.txt)
    add_subdirectory(${_dir})
  endif()
endforeach()

add_subdirectory(apps)

if(RAGRUSS_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(RAGRUSS_BUILD_BENCHMARKS)
  add_subdirectory(bench)
endif()
