# Generates ${CMAKE_BINARY_DIR}/generated/ragruss_version.cpp at every build; the file only changes
# (and only triggers a relink) when the git hash does.
set(RAGRUSS_VERSION_CPP ${CMAKE_BINARY_DIR}/generated/ragruss_version.cpp)
add_custom_target(ragruss_version_stamp
  COMMAND ${CMAKE_COMMAND} -DSRC=${PROJECT_SOURCE_DIR} -DOUT=${RAGRUSS_VERSION_CPP}
          -DVERSION=${PROJECT_VERSION} -P ${PROJECT_SOURCE_DIR}/cmake/WriteVersion.cmake
  BYPRODUCTS ${RAGRUSS_VERSION_CPP}
  COMMENT "ragruss version stamp")
