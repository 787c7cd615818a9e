ragruss_add_module(core
  DEPS ragruss_yaml nlohmann_json::nlohmann_json Threads::Threads
  PRIVATE_DEPS OpenSSL::Crypto)
target_sources(ragruss_core PRIVATE ${RAGRUSS_VERSION_CPP})
add_dependencies(ragruss_core ragruss_version_stamp)
target_compile_definitions(ragruss_core PRIVATE RAGRUSS_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
