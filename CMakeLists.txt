# The compiled closed-loop kernel (softtip_pin.sim._kernel), built by scikit-build-core.
# Build facts: ../shared ECOSYSTEM notes, summarised in kernel/README.md.
cmake_minimum_required(VERSION 3.18)
project(softtip_pin LANGUAGES NONE)

# The viewer package softtip_viz lives in viz/ (pyproject's wheel.packages cannot rename a folder).
install(DIRECTORY viz/ DESTINATION softtip_viz FILES_MATCHING PATTERN "*.py" PATTERN "py.typed" PATTERN "*.html" PATTERN "*.js" PATTERN "*.svg"
        PATTERN "*.css" PATTERN "__pycache__" EXCLUDE)  # viz/live/: the live page (softtip live)

# SOFTTIP_PURE_PYTHON=1 (environment) or -C cmake.define.SOFTTIP_KERNEL=OFF: the pure-Python package only.
option(SOFTTIP_KERNEL "Build the compiled kernel" ON)
# SOFTTIP_UNITY (default): kernel/src's files compiled as one translation unit. Each of them reads
# Pinocchio's headers (~8 s of CPU apiece) and the kernel's, so one unit is the least CPU for a whole
# build. OFF (-Ccmake.define.SOFTTIP_UNITY=OFF, while developing): one unit a file, the third-party
# headers precompiled once (~18 s to write, then ~1 s a file), an edit recompiles its file only.
option(SOFTTIP_UNITY "Compile kernel/src as one translation unit" ON)
# SOFTTIP_ALL_JOINTS: the kernel's dynamics also for spherical, ZYX, translation, ellipsoid, helical
# and universal joints (~8 s more of CPU); by default the joints a URDF makes (kernel/README.md).
option(SOFTTIP_ALL_JOINTS "Compile the kernel for every joint but composite and mimic" OFF)
if(DEFINED ENV{SOFTTIP_PURE_PYTHON} AND NOT "$ENV{SOFTTIP_PURE_PYTHON}" STREQUAL "" AND NOT "$ENV{SOFTTIP_PURE_PYTHON}" STREQUAL "0")
  set(SOFTTIP_KERNEL OFF)
endif()
if(NOT SOFTTIP_KERNEL)
  message(STATUS "softtip: building the pure-Python package only (no compiled kernel)")
  return()
endif()

include(CheckLanguage)
check_language(CXX)
if(NOT CMAKE_CXX_COMPILER)
  # one line (CMake wraps FATAL_ERROR text): what is missing and the pure-Python way
  message(STATUS "softtip: error: no C++17 compiler found; install g++ (apt-get install g++) or install the pure-Python package: SOFTTIP_PURE_PYTHON=1 pip install .")
  message(FATAL_ERROR "no C++ compiler (see the softtip line above)")
endif()
enable_language(CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python 3.10 COMPONENTS Interpreter Development.Module REQUIRED)

# nanobind and the cmeel prefixes (Pinocchio, Boost from libpinocchio; Eigen from cmeel-eigen) of the
# interpreter that builds us. Looked up at every configure: build isolation moves them between builds.
execute_process(COMMAND "${Python_EXECUTABLE}" -m nanobind --cmake_dir
                OUTPUT_VARIABLE _nb_dir OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
execute_process(COMMAND "${Python_EXECUTABLE}" -c
  "import os, sys; print(';'.join(os.path.join(p, 'cmeel.prefix') for p in sys.path if p and os.path.isdir(os.path.join(p, 'cmeel.prefix'))))"
  OUTPUT_VARIABLE _cmeel OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
execute_process(COMMAND "${Python_EXECUTABLE}" -c
  "from importlib.metadata import version; print(version('libpinocchio'))"
  OUTPUT_VARIABLE SOFTTIP_PINOCCHIO_VERSION OUTPUT_STRIP_TRAILING_WHITESPACE COMMAND_ERROR_IS_FATAL ANY)
unset(nanobind_DIR CACHE)
find_package(nanobind CONFIG REQUIRED HINTS "${_nb_dir}" NO_DEFAULT_PATH)

unset(_pin_inc CACHE)
unset(_eigen_inc CACHE)
unset(_pin_lib CACHE)
unset(_coal_lib CACHE)
unset(_coal_inc CACHE)
unset(_boost_python_lib CACHE)
set(_incs)
set(_libdirs)
foreach(p IN LISTS _cmeel)
  list(APPEND _incs "${p}/include" "${p}/include/eigen3")
  list(APPEND _libdirs "${p}/lib")
endforeach()
find_path(_pin_inc pinocchio/multibody.hpp HINTS ${_incs} NO_DEFAULT_PATH REQUIRED)
find_path(_eigen_inc Eigen/Core HINTS ${_incs} NO_DEFAULT_PATH REQUIRED)
find_library(_pin_lib NAMES pinocchio_default HINTS ${_libdirs} NO_DEFAULT_PATH REQUIRED)
# coal (Pinocchio's collision library, in the same prefix): the mesh surface's point query (mesh_surface.hpp)
find_path(_coal_inc coal/distance.h HINTS ${_incs} NO_DEFAULT_PATH REQUIRED)
find_library(_coal_lib NAMES coal HINTS ${_libdirs} NO_DEFAULT_PATH REQUIRED)
# Boost.Python: the robot model crosses as the pinocchio::Model behind the pin.Model (kernel/src/model.cpp)
find_library(_boost_python_lib NAMES boost_python${Python_VERSION_MAJOR}${Python_VERSION_MINOR}
             HINTS ${_libdirs} NO_DEFAULT_PATH REQUIRED)
message(STATUS "softtip: Pinocchio ${SOFTTIP_PINOCCHIO_VERSION} at ${_pin_lib}; Eigen at ${_eigen_inc}")

# The same sources, compiler, flags and dependencies built before (the other of `pip install .` and
# `pip install -e .`): install that file, compile nothing (kernel/cmake/cache.cmake).
include(kernel/cmake/cache.cmake)
softtip_kernel_cache_lookup(_cached_kernel)
if(_cached_kernel)
  message(STATUS "softtip: the kernel for these sources, compiler, flags and dependencies is cached: "
                 "${_cached_kernel} (nothing to compile)")
  install(PROGRAMS "${_cached_kernel}" DESTINATION softtip_pin/sim)
  return()
endif()

# kernel/src: one binding file per concept (kernel/README.md), assembled by kernel.cpp's NB_MODULE
nanobind_add_module(_kernel NB_STATIC
  kernel/src/kernel.cpp
  kernel/src/model.cpp
  kernel/src/plant.cpp
  kernel/src/controllers.cpp
  kernel/src/simulate.cpp
  kernel/src/batch.cpp)
# nanobind's own 11 sources as one translation unit: each re-reads Python.h and nanobind's headers
# (17 s of CPU as 11 files, 6 s as one).
if(TARGET nanobind-static)
  set_target_properties(nanobind-static PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 0)
endif()
target_include_directories(_kernel PRIVATE kernel/include)
if(SOFTTIP_UNITY)
  set_target_properties(_kernel PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 0)
else()
  target_precompile_headers(_kernel PRIVATE
    <nanobind/nanobind.h> <nanobind/ndarray.h> <nanobind/eigen/dense.h> <nanobind/stl/array.h>
    <nanobind/stl/string.h> <nanobind/stl/unique_ptr.h> <nanobind/stl/vector.h>
    <pinocchio/multibody.hpp> <pinocchio/algorithm/cholesky.hpp> <pinocchio/algorithm/energy.hpp>
    <pinocchio/algorithm/frames.hpp> <pinocchio/algorithm/jacobian.hpp>
    <pinocchio/algorithm/joint-configuration.hpp> <pinocchio/algorithm/rnea.hpp>)
endif()
target_include_directories(_kernel SYSTEM PRIVATE "${_pin_inc}" "${_eigen_inc}" "${_coal_inc}")
find_package(Threads REQUIRED)  # run_batch's thread pool (kernel/include/softtip/batch.hpp)
target_link_libraries(_kernel PRIVATE "${_pin_lib}" "${_coal_lib}" "${_boost_python_lib}" Threads::Threads)
target_compile_definitions(_kernel PRIVATE
  PINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION
  BOOST_MPL_LIMIT_LIST_SIZE=30
  BOOST_MPL_LIMIT_VECTOR_SIZE=30
  BOOST_MPL_CFG_NO_PREPROCESSED_HEADERS
  BOOST_FUSION_INVOKE_MAX_ARITY=12
  SOFTTIP_PINOCCHIO_VERSION="${SOFTTIP_PINOCCHIO_VERSION}")
if(SOFTTIP_ALL_JOINTS)
  target_compile_definitions(_kernel PRIVATE SOFTTIP_ALL_JOINTS)
endif()
# -ffp-contract=off: no fused multiply-add the numpy reference does not do. Never -march=native:
# Eigen's alignment must match the wheel's (16 bytes).
target_compile_options(_kernel PRIVATE -O3 -ffp-contract=off -Wno-deprecated-declarations)
# softtip_pin/sim/_kernel.so (the simulation layer's binary) -> site-packages/cmeel.prefix/lib (the pin wheel's libraries)
set_target_properties(_kernel PROPERTIES INSTALL_RPATH "$ORIGIN/../../cmeel.prefix/lib" BUILD_WITH_INSTALL_RPATH ON)
install(TARGETS _kernel LIBRARY DESTINATION softtip_pin/sim)
softtip_kernel_cache_store(_kernel)
