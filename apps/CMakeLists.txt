# The one executable. Each subcommand lives in ragruss/cmd_<name>.cpp and registers itself.
file(GLOB _cmd_srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/ragruss/*.cpp)
add_executable(ragruss ${_cmd_srcs})
get_property(_modules GLOBAL PROPERTY RAGRUSS_MODULES)
target_link_libraries(ragruss PRIVATE ${_modules} CLI11::CLI11 ${TORCH_LIBRARIES} ${OpenCV_LIBS} OpenMP::OpenMP_CXX)
target_include_directories(ragruss PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
target_compile_options(ragruss PRIVATE -Wall -Wextra -Wno-unused-parameter)
