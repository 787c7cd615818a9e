# Fuzz targets: tests/fuzz/<name>_fuzz.cpp, seed corpus tests/data/fuzz/<name>/.
#   RAGRUSS_FUZZ=ON (clang, `make fuzz`): <name>_fuzz, a libFuzzer binary, ASan + UBSan.
#   otherwise: <name>_replay (the same source with replay_main.cpp), and the unit test
#   fuzz_replay_<name> that replays the corpus, so `make test` needs no clang.
# Most are torch-free (the vision config reader is compiled in from its torch-free source); the
# checkpoint readers (safetensors, torch_zip, pickle) and the bundle's parsers (bundle_manifest,
# serve_request) link libtorch.
add_library(ragruss_fuzz_support STATIC fuzz_support.cpp)
target_link_libraries(ragruss_fuzz_support PUBLIC ragruss::core)
target_include_directories(ragruss_fuzz_support PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})

# lib/vision/src/vision_config.cpp needs only core and nlohmann_json; linking ragruss::vision would pull torch.
add_library(ragruss_fuzz_vision_config STATIC ${PROJECT_SOURCE_DIR}/lib/vision/src/vision_config.cpp)
target_include_directories(ragruss_fuzz_vision_config PUBLIC ${PROJECT_SOURCE_DIR}/lib/vision/include)
target_link_libraries(ragruss_fuzz_vision_config PUBLIC ragruss::core nlohmann_json::nlohmann_json)

# The torch targets. In the normal build they link the modules. ragruss::bundle links every torch
# module (about a full build with the sanitizers), and what these targets need of it is two
# torch-light files: under RAGRUSS_FUZZ (clang, `make fuzz`) and RAGRUSS_SANITIZE (`make test-asan`)
# those are compiled here. Under RAGRUSS_FUZZ lib/checkpoint is compiled here too, without the shared
# precompiled header; `make test-asan` links ragruss::checkpoint, whose header has an owner of its own.
if(RAGRUSS_FUZZ OR RAGRUSS_SANITIZE)
  # verify_bundle and the request parser; bundle.h's other declarations are headers only here.
  add_library(ragruss_fuzz_bundle STATIC ${PROJECT_SOURCE_DIR}/lib/bundle/src/verify.cpp
                                         ${PROJECT_SOURCE_DIR}/lib/bundle/src/request.cpp)
  target_include_directories(ragruss_fuzz_bundle PUBLIC ${PROJECT_SOURCE_DIR}/lib/bundle/include
                             ${PROJECT_SOURCE_DIR}/lib/llm/include ${PROJECT_SOURCE_DIR}/lib/vision/include
                             ${PROJECT_SOURCE_DIR}/lib/vlm/include ${PROJECT_SOURCE_DIR}/lib/compat/include
                             PRIVATE ${OpenCV_INCLUDE_DIRS})
  target_link_libraries(ragruss_fuzz_bundle PUBLIC ragruss::core ragruss::workflow nlohmann_json::nlohmann_json
                        ${TORCH_LIBRARIES} ${OpenCV_LIBS})
  set(_fuzz_bundle ragruss_fuzz_bundle)
else()
  set(_fuzz_bundle ragruss::bundle)
endif()
if(RAGRUSS_FUZZ)
  file(GLOB _fuzz_checkpoint_srcs CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/lib/checkpoint/src/*.cpp)
  add_library(ragruss_fuzz_checkpoint STATIC ${_fuzz_checkpoint_srcs})
  target_include_directories(ragruss_fuzz_checkpoint PUBLIC ${PROJECT_SOURCE_DIR}/lib/checkpoint/include)
  target_link_libraries(ragruss_fuzz_checkpoint PUBLIC ragruss::core nlohmann_json::nlohmann_json ${TORCH_LIBRARIES}
                        PRIVATE ZLIB::ZLIB)
  set(_fuzz_checkpoint ragruss_fuzz_checkpoint)
else()
  set(_fuzz_checkpoint ragruss::checkpoint)
endif()

set(RAGRUSS_FUZZ_CORPORA ${PROJECT_SOURCE_DIR}/tests/data/fuzz)

function(ragruss_add_fuzz_target name)
  if(RAGRUSS_FUZZ)
    add_executable(${name}_fuzz ${name}_fuzz.cpp)
    target_link_libraries(${name}_fuzz PRIVATE ${ARGN} ragruss_fuzz_support)
    target_link_options(${name}_fuzz PRIVATE -fsanitize=fuzzer)
    set_property(GLOBAL APPEND PROPERTY RAGRUSS_FUZZ_TARGETS ${name}_fuzz)
  else()
    add_executable(${name}_replay ${name}_fuzz.cpp replay_main.cpp)
    target_link_libraries(${name}_replay PRIVATE ${ARGN} ragruss_fuzz_support)
    add_test(NAME fuzz_replay_${name} COMMAND ${name}_replay ${RAGRUSS_FUZZ_CORPORA}/${name})
    set_tests_properties(fuzz_replay_${name} PROPERTIES LABELS unit TIMEOUT 120
      ENVIRONMENT "RAGRUSS_SOURCE_DIR=${PROJECT_SOURCE_DIR}")
  endif()
endfunction()

ragruss_add_fuzz_target(metaimage ragruss::volume)
ragruss_add_fuzz_target(nrrd ragruss::volume)
ragruss_add_fuzz_target(hdf5_volume ragruss::volume)
ragruss_add_fuzz_target(annotation ragruss::volume ragruss::workflow)
ragruss_add_fuzz_target(workflow ragruss::workflow)
ragruss_add_fuzz_target(hf_config ragruss_fuzz_vision_config nlohmann_json::nlohmann_json)
ragruss_add_fuzz_target(config_yaml ragruss::phantom ragruss::sim ragruss_fuzz_vision_config)
ragruss_add_fuzz_target(recipe ragruss::dataset ragruss::workflow)
ragruss_add_fuzz_target(conversations ragruss::dataset)
ragruss_add_fuzz_target(experiment ragruss::experiment)
ragruss_add_fuzz_target(safetensors ${_fuzz_checkpoint})
ragruss_add_fuzz_target(torch_zip ${_fuzz_checkpoint})
ragruss_add_fuzz_target(pickle ${_fuzz_checkpoint})
ragruss_add_fuzz_target(bundle_manifest ${_fuzz_bundle} ragruss::workflow)
ragruss_add_fuzz_target(serve_request ${_fuzz_bundle} ragruss::workflow)

if(RAGRUSS_FUZZ)
  get_property(_fuzz_targets GLOBAL PROPERTY RAGRUSS_FUZZ_TARGETS)
  add_custom_target(fuzz_targets DEPENDS ${_fuzz_targets})
endif()
