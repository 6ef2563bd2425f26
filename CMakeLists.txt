cmake_minimum_required(VERSION 3.16)
project(segforce VERSION 0.1.0 LANGUAGES C CXX)

option(SEGFORCE_TESTS "Build the GoogleTest suite (run with ctest)" ON)
option(SEGFORCE_BENCH "Build the benchmark executables in bench/" ON)
option(SEGFORCE_WERROR "Treat compiler warnings as errors" OFF)
option(SEGFORCE_NATIVE "Host (OpenMP) builds with GCC/Clang: -march=native (contraction stays off)" OFF)
set(SEGFORCE_BACKEND "openmp" CACHE STRING "Kokkos backend the build expects: openmp, cuda or hip")
set_property(CACHE SEGFORCE_BACKEND PROPERTY STRINGS openmp cuda hip)
set(SEGFORCE_SANITIZE "" CACHE STRING "Sanitizers for debug builds, e.g. address,undefined")

set(CMAKE_CXX_STANDARD 17 CACHE STRING "")
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "" FORCE)
endif()

# Kokkos: an installed one wins (Kokkos_ROOT / CMAKE_PREFIX_PATH); otherwise the one that
# scripts/setup.sh built in the cache folder for the asked backend.
if(DEFINED ENV{SEGFORCE_CACHE})
  set(_segforce_cache "$ENV{SEGFORCE_CACHE}")
else()
  set(_segforce_cache "$ENV{HOME}/.cache/segforce")
endif()
set(_kokkos_hints "${_segforce_cache}/kokkos/3.4.01-${SEGFORCE_BACKEND}")
file(GLOB _kokkos_arch_hints "${_segforce_cache}/kokkos/3.4.01-${SEGFORCE_BACKEND}-*")
list(APPEND _kokkos_hints ${_kokkos_arch_hints})
if(SEGFORCE_BACKEND STREQUAL "cuda")
  # Under CMake 4 an installed CUDA Kokkos needs CUDA::cudart_static_deps from this first.
  find_package(CUDAToolkit REQUIRED)
endif()
find_package(Kokkos 3.4 REQUIRED CONFIG HINTS ${_kokkos_hints})
message(STATUS "segforce: Kokkos ${Kokkos_VERSION} from ${Kokkos_DIR}, devices: ${Kokkos_DEVICES}")
if(SEGFORCE_BACKEND STREQUAL "cuda")
  kokkos_check(DEVICES CUDA)
elseif(SEGFORCE_BACKEND STREQUAL "hip")
  kokkos_check(DEVICES HIP)
else()
  kokkos_check(DEVICES OpenMP)
endif()
# On a GPU backend every test holds the one device, so that `ctest -jN` runs them one at a time:
# processes that time-share a card, each blocking on a read every step, ran 10-200 times slower
# than on the CPU (bench/RESULTS.md, session 20). Empty on the CPU.
set(SEGFORCE_DEVICE_TEST_LOCK "")
if(SEGFORCE_BACKEND STREQUAL "cuda" OR SEGFORCE_BACKEND STREQUAL "hip")
  set(SEGFORCE_DEVICE_TEST_LOCK RESOURCE_LOCK segforce_device)
endif()

find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(HDF5 REQUIRED COMPONENTS C)
find_package(toml11 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(Threads REQUIRED)

# Commit and machine facts stamped into every output file and benchmark record.
execute_process(COMMAND git rev-parse --short=12 HEAD WORKING_DIRECTORY ${CMAKE_SOURCE_DIR}
  OUTPUT_VARIABLE SEGFORCE_GIT_COMMIT OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
execute_process(COMMAND git status --porcelain --untracked-files=no WORKING_DIRECTORY ${CMAKE_SOURCE_DIR}
  OUTPUT_VARIABLE _dirty OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
# A copy of the tree whose git history is not the source's (a `git archive` tarball, the GPU
# machine's copy of a working tree: scripts/device.sh stamp) names its commit instead.
set(SEGFORCE_GIT_COMMIT_OVERRIDE "" CACHE STRING "commit to stamp instead of the checkout's own (empty: git's)")
if(SEGFORCE_GIT_COMMIT_OVERRIDE)
  set(SEGFORCE_GIT_COMMIT "${SEGFORCE_GIT_COMMIT_OVERRIDE}")
elseif(NOT SEGFORCE_GIT_COMMIT)
  set(SEGFORCE_GIT_COMMIT "unknown")
elseif(_dirty)
  set(SEGFORCE_GIT_COMMIT "${SEGFORCE_GIT_COMMIT}-dirty")
endif()
configure_file(host/version.hpp.in ${CMAKE_BINARY_DIR}/generated/segforce/version.hpp @ONLY)
# Re-stamp when the checkout moves: a commit, a checkout or a `git add` re-runs this configure
# step at the next build (edits not yet added to the index do not; the stamp is that of the last
# configure).
if(EXISTS "${CMAKE_SOURCE_DIR}/.git/HEAD")
  set(_git_stamp_deps "${CMAKE_SOURCE_DIR}/.git/HEAD")
  file(READ "${CMAKE_SOURCE_DIR}/.git/HEAD" _git_head)
  if(_git_head MATCHES "^ref: ([^\n]+)")
    string(STRIP "${CMAKE_MATCH_1}" _git_ref)
    if(EXISTS "${CMAKE_SOURCE_DIR}/.git/${_git_ref}")
      list(APPEND _git_stamp_deps "${CMAKE_SOURCE_DIR}/.git/${_git_ref}")
    endif()
  endif()
  if(EXISTS "${CMAKE_SOURCE_DIR}/.git/index")
    list(APPEND _git_stamp_deps "${CMAKE_SOURCE_DIR}/.git/index")
  endif()
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${_git_stamp_deps})
endif()

add_library(segforce_warnings INTERFACE)
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang" AND NOT SEGFORCE_BACKEND STREQUAL "cuda")
  target_compile_options(segforce_warnings INTERFACE -Wall -Wextra -Wno-unused-parameter)
  if(SEGFORCE_WERROR)
    target_compile_options(segforce_warnings INTERFACE -Werror)
  endif()
endif()
if(SEGFORCE_SANITIZE)
  target_compile_options(segforce_warnings INTERFACE -fsanitize=${SEGFORCE_SANITIZE} -fno-omit-frame-pointer)
  target_link_options(segforce_warnings INTERFACE -fsanitize=${SEGFORCE_SANITIZE})
endif()

file(GLOB SEGFORCE_KERNEL_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/kernels/*.cpp)
file(GLOB_RECURSE SEGFORCE_HOST_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/host/*.cpp)
list(FILTER SEGFORCE_HOST_SOURCES EXCLUDE REGEX "host/cli/main\\.cpp$")

add_library(segforce_core STATIC ${SEGFORCE_KERNEL_SOURCES} ${SEGFORCE_HOST_SOURCES})
target_include_directories(segforce_core PUBLIC ${CMAKE_SOURCE_DIR} ${CMAKE_BINARY_DIR}/generated)
target_link_libraries(segforce_core PUBLIC Kokkos::kokkos Eigen3::Eigen HDF5::HDF5 toml11::toml11
  CLI11::CLI11 nlohmann_json::nlohmann_json Threads::Threads PRIVATE segforce_warnings)

# The contact law is written so that the two sides of a pair get exactly negated results
# (kernels/hertz_mindlin.hpp), which momentum conservation and the per-side springs rely on.
# Fused multiply-adds that a compiler forms on its own (nvcc and hipcc do by default, GCC with
# -march=native) break that: fma(a, b, c d) != fma(c, d, a b). Contraction is off everywhere.
if(SEGFORCE_BACKEND STREQUAL "cuda")
  target_compile_options(segforce_core PUBLIC $<$<COMPILE_LANGUAGE:CXX>:--fmad=false>)
endif()
if(CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
  target_compile_options(segforce_core PUBLIC $<$<COMPILE_LANGUAGE:CXX>:-ffp-contract=off>)
endif()
# The instruction set of the build machine for the host code (AVX2/AVX-512: more registers for
# the contact kernel, roundsd inline). Binaries then run only on such CPUs, hence off by default.
# -ffp-contract=off above still holds: the FMA instructions are there but never formed on their own.
if(SEGFORCE_NATIVE)
  if(NOT SEGFORCE_BACKEND STREQUAL "openmp" OR NOT CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    message(FATAL_ERROR "SEGFORCE_NATIVE: only for the openmp backend with GCC or Clang")
  endif()
  target_compile_options(segforce_core PUBLIC $<$<COMPILE_LANGUAGE:CXX>:-march=native>)
endif()

add_executable(segforce host/cli/main.cpp)
target_link_libraries(segforce PRIVATE segforce_core segforce_warnings)

if(SEGFORCE_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(SEGFORCE_BENCH)
  add_subdirectory(bench)
endif()
