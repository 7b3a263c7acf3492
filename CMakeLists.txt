# The compiled search core, baselines._core (pybind11), built by scikit-build-core.
# Without a C++ compiler nothing is built and the baselines run their Python reference.
cmake_minimum_required(VERSION 3.15...3.31)
project(mapfbench_core LANGUAGES NONE)

include(CheckLanguage)
check_language(CXX)
if(NOT CMAKE_CXX_COMPILER)
  message(WARNING "mapfbench: no C++ compiler found; baselines._core is not built and the "
                  "planners use their Python implementation")
  return()
endif()
enable_language(CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python 3.11 REQUIRED COMPONENTS Interpreter Development.Module)
find_package(pybind11 CONFIG REQUIRED)

pybind11_add_module(_core MODULE src/core/spacetime.cpp src/core/mdd.cpp src/core/conflicts.cpp
                    src/core/pibt.cpp src/core/cover.cpp src/core/classify.cpp
                    src/core/distances.cpp src/core/reservations.cpp src/core/lacam.cpp)
# The focal bound floor(w * f + eps) must round exactly as Python's floats do.
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(_core PRIVATE -ffp-contract=off)
endif()
install(TARGETS _core LIBRARY DESTINATION baselines)
