# The tactile daemon as a ROS 2 package: installs the Rust binary where `ros2 run tactile
# tactile` looks, <prefix>/lib/tactile/tactile, with the ament index marker (ament_package())
# and the launch file in share/tactile/launch.
#
#   colcon build                     # runs `cargo build --release -p tactile` in the repository
#   colcon build --cmake-args -DTACTILE_BINARY=/path/to/tactile   # installs a prebuilt binary
#
# Why ament_cmake and not colcon-cargo / colcon-ros-cargo: the daemon needs no ROS library
# (it speaks DDS and CDR itself), so nothing has to be generated for Rust; a CMake package
# needs only what every ROS workspace has (ament_cmake) and cargo on PATH.
cmake_minimum_required(VERSION 3.18)  # find_program(... REQUIRED)
project(tactile NONE)

find_package(ament_cmake REQUIRED)

set(TACTILE_BINARY "" CACHE FILEPATH "prebuilt tactile executable (empty: build it with cargo)")
get_filename_component(_default_source "${CMAKE_CURRENT_SOURCE_DIR}/../.." ABSOLUTE)
set(TACTILE_SOURCE_DIR "${_default_source}" CACHE PATH "the tactile Cargo workspace")
set(TACTILE_TARGET_DIR "${TACTILE_SOURCE_DIR}/target" CACHE PATH
  "cargo's target folder (default: the repository's own, so a cargo build is reused)")
set(TACTILE_CARGO_ARGS "" CACHE STRING "more arguments for cargo build (e.g. --locked)")

if(TACTILE_BINARY)
  if(NOT EXISTS "${TACTILE_BINARY}")
    message(FATAL_ERROR "TACTILE_BINARY=${TACTILE_BINARY} does not exist")
  endif()
  set(_binary "${TACTILE_BINARY}")
else()
  find_program(CARGO cargo REQUIRED)
  if(NOT EXISTS "${TACTILE_SOURCE_DIR}/Cargo.toml")
    message(FATAL_ERROR "no Cargo.toml in TACTILE_SOURCE_DIR=${TACTILE_SOURCE_DIR}")
  endif()
  # colcon must not take cargo's target folder (or a test venv in it) for packages.
  file(MAKE_DIRECTORY "${TACTILE_TARGET_DIR}")
  file(TOUCH "${TACTILE_TARGET_DIR}/COLCON_IGNORE")
  set(_binary "${TACTILE_TARGET_DIR}/release/tactile")
  separate_arguments(_cargo_args UNIX_COMMAND "${TACTILE_CARGO_ARGS}")
  # Always run: cargo itself knows whether anything changed.
  add_custom_target(tactile_cargo ALL
    COMMAND "${CARGO}" build --release -p tactile --target-dir "${TACTILE_TARGET_DIR}" ${_cargo_args}
    WORKING_DIRECTORY "${TACTILE_SOURCE_DIR}"
    USES_TERMINAL
    COMMENT "cargo build --release -p tactile")
endif()

install(PROGRAMS "${_binary}" DESTINATION lib/${PROJECT_NAME})
install(FILES "${TACTILE_SOURCE_DIR}/launch-scripts/tactile.launch.py"
  DESTINATION share/${PROJECT_NAME}/launch)

ament_package()
