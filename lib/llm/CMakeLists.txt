ragruss_add_module(llm TORCH PCH
  DEPS ragruss::core ragruss::checkpoint ragruss::compat nlohmann_json::nlohmann_json
  PRIVATE_DEPS ${CMAKE_DL_LIBS})

# SentencePiece lives in a module loaded at run time with its own symbol scope: Debian's
# libsentencepiece exports a bundled protobuf-lite 3.14 that clashes with libtorch's libprotobuf 3.21
# when both are linked into one program (see spm/spm_backend.h).
add_library(ragruss_llm_spm MODULE spm/spm_shim.cpp)
target_link_libraries(ragruss_llm_spm PRIVATE PkgConfig::SENTENCEPIECE)
target_compile_options(ragruss_llm_spm PRIVATE -Wall -Wextra -Wno-unused-parameter -fvisibility=hidden)
set_target_properties(ragruss_llm_spm PROPERTIES LIBRARY_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/lib)
add_dependencies(ragruss_llm ragruss_llm_spm)
target_include_directories(ragruss_llm PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/spm)
# Only the loader needs the module's build-tree path (kept off the shared precompiled header's flags).
set_source_files_properties(src/spm_loader.cpp PROPERTIES
  COMPILE_DEFINITIONS RAGRUSS_LLM_SPM_MODULE="$<TARGET_FILE:ragruss_llm_spm>")
