# A content-addressed cache of the built kernel (softtip_pin/sim/_kernel*.so), so that `pip install .`
# then `pip install -e ".[test]"` (two builds, two build-isolation environments with fresh paths and
# header times: ninja would recompile everything) compile it once.
#
# The key is the SHA-256 of everything the built file depends on: every file of kernel/include,
# kernel/src, kernel/cmake and CMakeLists.txt, the compiler (its --version line and the SHA-256 of
# the driver), the build type and every compile and link flag, the SOFTTIP_* options, the Python version and extension suffix, the
# platform, the versions of libpinocchio, cmeel-eigen, cmeel-boost and nanobind, and the SHA-256 of
# the libraries linked (libpinocchio_default, libboost_python) and of Pinocchio's config.hpp, Eigen's
# Macros.h and nanobind's sources and headers. An entry is written only after a successful link,
# under a temporary name renamed into place, with its own SHA-256 checked before it is reused.
#
# Where: $SOFTTIP_KERNEL_CACHE, else build/kernel-cache/ in the source tree (pip builds a local folder
# in place); SOFTTIP_KERNEL_CACHE=off (or 0, no, false) turns it off. build/kernel-cache/<key>/key.txt
# lists what an entry was keyed on. The 8 most recent entries are kept.

set(SOFTTIP_CACHE_KEEP 8)

function(_softtip_cache_root out)
  set(root "${CMAKE_SOURCE_DIR}/build/kernel-cache")
  if(DEFINED ENV{SOFTTIP_KERNEL_CACHE})
    set(root "$ENV{SOFTTIP_KERNEL_CACHE}")
    string(TOLOWER "${root}" low)
    if(low STREQUAL "" OR low STREQUAL "0" OR low STREQUAL "off" OR low STREQUAL "no" OR low STREQUAL "false")
      set(root "")
    endif()
  endif()
  set(${out} "${root}" PARENT_SCOPE)
endfunction()

function(_softtip_hash_files out base)
  set(acc "")
  foreach(f IN LISTS ARGN)
    if(EXISTS "${f}" AND NOT IS_DIRECTORY "${f}")
      file(SHA256 "${f}" h)
      file(RELATIVE_PATH r "${base}" "${f}")
      string(APPEND acc "file ${r} ${h}\n")
    else()
      string(APPEND acc "file ${f} missing\n")
    endif()
  endforeach()
  set(${out} "${acc}" PARENT_SCOPE)
endfunction()

# softtip_kernel_cache_lookup(<hit>): computes the key; <hit> is the cached file (or "" on a miss).
# Needs: Python_EXECUTABLE, NB_SUFFIX, _nb_dir, _pin_inc, _eigen_inc, _pin_lib, _boost_python_lib.
function(softtip_kernel_cache_lookup hit)
  set(${hit} "" PARENT_SCOPE)
  _softtip_cache_root(root)
  if(root STREQUAL "")
    message(STATUS "softtip: kernel cache off (SOFTTIP_KERNEL_CACHE)")
    return()
  endif()
  string(TOUPPER "${CMAKE_BUILD_TYPE}" cfg)
  execute_process(COMMAND "${CMAKE_CXX_COMPILER}" --version OUTPUT_VARIABLE cxx_version ERROR_QUIET)
  string(REGEX REPLACE "\n.*" "" cxx_version "${cxx_version}")
  string(REGEX REPLACE "^[^ ]+ (.*)$" "\\1" cxx_version "${cxx_version}")  # c++ or g++: one binary (hashed)
  file(SHA256 "${CMAKE_CXX_COMPILER}" cxx_hash)
  execute_process(COMMAND "${Python_EXECUTABLE}" -c [=[
from importlib.metadata import PackageNotFoundError, version
for d in ("libpinocchio", "cmeel-eigen", "cmeel-boost", "nanobind"):
    try:
        print(f"dist {d} {version(d)}")
    except PackageNotFoundError:
        print(f"dist {d} none")
]=] OUTPUT_VARIABLE dists COMMAND_ERROR_IS_FATAL ANY)
  set(parts "softtip kernel cache key, format 1\n")
  string(APPEND parts "compiler ${CMAKE_CXX_COMPILER_ID} ${CMAKE_CXX_COMPILER_VERSION} ${cxx_hash} ${cxx_version}\n")
  string(APPEND parts "build-type ${CMAKE_BUILD_TYPE}\n")
  foreach(v CMAKE_CXX_FLAGS CMAKE_CXX_FLAGS_${cfg} CMAKE_SHARED_LINKER_FLAGS CMAKE_SHARED_LINKER_FLAGS_${cfg}
            CMAKE_MODULE_LINKER_FLAGS CMAKE_MODULE_LINKER_FLAGS_${cfg} CMAKE_CXX_STANDARD
            CMAKE_INTERPROCEDURAL_OPTIMIZATION CMAKE_CXX_COMPILER_TARGET CMAKE_SYSROOT SOFTTIP_UNITY
            SOFTTIP_ALL_JOINTS)
    string(APPEND parts "var ${v}=${${v}}\n")
  endforeach()
  string(APPEND parts "env CPPFLAGS=$ENV{CPPFLAGS}\n")
  string(APPEND parts "python ${Python_VERSION} ${NB_SUFFIX}\n")
  string(APPEND parts "system ${CMAKE_SYSTEM_NAME} ${CMAKE_SYSTEM_PROCESSOR}\n")
  string(APPEND parts "${dists}")
  file(GLOB_RECURSE kernel_files LIST_DIRECTORIES false "${CMAKE_SOURCE_DIR}/kernel/include/*"
       "${CMAKE_SOURCE_DIR}/kernel/src/*" "${CMAKE_SOURCE_DIR}/kernel/cmake/*")
  list(FILTER kernel_files EXCLUDE REGEX "(/__pycache__/|\\.pyc$|~$|\\.swp$)")
  list(SORT kernel_files)
  _softtip_hash_files(own "${CMAKE_SOURCE_DIR}" "${CMAKE_SOURCE_DIR}/CMakeLists.txt" ${kernel_files})
  string(APPEND parts "${own}")
  get_filename_component(nb_root "${_nb_dir}" DIRECTORY)  # nanobind/cmake -> nanobind
  file(GLOB_RECURSE nb_files LIST_DIRECTORIES false "${nb_root}/src/*" "${nb_root}/include/*" "${nb_root}/ext/*")
  list(SORT nb_files)
  _softtip_hash_files(nb "${nb_root}" ${nb_files})
  string(APPEND parts "${nb}")
  _softtip_hash_files(deps "/" "${_pin_lib}" "${_boost_python_lib}" "${_pin_inc}/pinocchio/config.hpp"
                      "${_eigen_inc}/Eigen/src/Core/util/Macros.h")
  # the dependencies' paths change with every build-isolation environment: only their content counts
  string(REGEX REPLACE "file [^\n]*/(lib[^/\n]*|pinocchio/config\\.hpp|Eigen/src/Core/util/Macros\\.h) "
         "dep \\1 " deps "${deps}")
  string(APPEND parts "${deps}")
  string(SHA256 key "${parts}")
  set(entry "${root}/${key}")
  file(WRITE "${CMAKE_BINARY_DIR}/softtip-kernel-key.txt" "${parts}")
  set(SOFTTIP_KERNEL_CACHE_ENTRY "${entry}" PARENT_SCOPE)
  set(file "${entry}/_kernel${NB_SUFFIX}")
  if(EXISTS "${file}" AND EXISTS "${file}.sha256")
    file(SHA256 "${file}" got)
    file(READ "${file}.sha256" want)
    string(STRIP "${want}" want)
    if(got STREQUAL want)
      file(TOUCH_NOCREATE "${entry}/key.txt")  # most recently used
      set(${hit} "${file}" PARENT_SCOPE)
      return()
    endif()
    message(STATUS "softtip: the cached kernel ${file} is damaged: rebuilding it")
  endif()
  message(STATUS "softtip: no cached kernel for key ${key}: compiling it (then cached in ${root})")
endfunction()

# softtip_kernel_cache_store(<target>): after a successful link, the built file goes into the entry.
function(softtip_kernel_cache_store target)
  if(NOT SOFTTIP_KERNEL_CACHE_ENTRY)
    return()
  endif()
  set(entry "${SOFTTIP_KERNEL_CACHE_ENTRY}")
  set(name "_kernel${NB_SUFFIX}")
  add_custom_command(TARGET ${target} POST_BUILD
    COMMAND "${CMAKE_COMMAND}" -E make_directory "${entry}"
    COMMAND "${CMAKE_COMMAND}" -E copy "${CMAKE_BINARY_DIR}/softtip-kernel-key.txt" "${entry}/key.txt"
    COMMAND "${CMAKE_COMMAND}" -E copy "$<TARGET_FILE:${target}>" "${entry}/${name}.tmp"
    COMMAND "${CMAKE_COMMAND}" -DFILE=${entry}/${name}.tmp -DOUT=${entry}/${name}.sha256
            -P "${CMAKE_SOURCE_DIR}/kernel/cmake/sha256.cmake"
    COMMAND "${CMAKE_COMMAND}" -E rename "${entry}/${name}.tmp" "${entry}/${name}"
    COMMENT "softtip: caching the kernel in ${entry}"
    VERBATIM)
  # forget all but the most recently used entries
  get_filename_component(root "${entry}" DIRECTORY)
  file(GLOB entries LIST_DIRECTORIES true "${root}/*")
  set(stamped)
  foreach(e IN LISTS entries)
    if(IS_DIRECTORY "${e}" AND NOT e STREQUAL entry)
      file(TIMESTAMP "${e}/key.txt" t "%s")
      if(t STREQUAL "")
        set(t 0)
      endif()
      list(APPEND stamped "${t}|${e}")
    endif()
  endforeach()
  list(SORT stamped COMPARE NATURAL ORDER DESCENDING)
  math(EXPR keep "${SOFTTIP_CACHE_KEEP} - 1")
  list(LENGTH stamped n)
  if(n GREATER keep)
    list(SUBLIST stamped ${keep} -1 old)
    foreach(s IN LISTS old)
      string(REGEX REPLACE "^[0-9]*\\|" "" e "${s}")
      file(REMOVE_RECURSE "${e}")
    endforeach()
  endif()
endfunction()
