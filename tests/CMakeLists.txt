find_package(GTest REQUIRED)
include(GoogleTest)

# One executable for the suite; Kokkos is initialised once by tests/main.cpp.
file(GLOB SEGFORCE_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/test_*.cpp)
add_executable(segforce_tests main.cpp ${SEGFORCE_TEST_SOURCES})
target_link_libraries(segforce_tests PRIVATE segforce_core GTest::gtest segforce_warnings)
target_compile_definitions(segforce_tests PRIVATE
  SEGFORCE_PROBE="$<TARGET_FILE:determinism_probe>"
  SEGFORCE_EXE="$<TARGET_FILE:segforce>"
  SEGFORCE_SOURCE_DIR="${CMAKE_SOURCE_DIR}")

# Prints a hash of a short trajectory; the determinism test runs it at several thread counts.
add_executable(determinism_probe determinism_probe.cpp)
target_link_libraries(determinism_probe PRIVATE segforce_core segforce_warnings)
add_dependencies(segforce_tests determinism_probe segforce)

# Every test runs twice on the default backend: with 2 threads and with 1. OpenMP's default
# (spinning) wait: passive waiting ran the 2-thread tests at half the speed on an idle 2-core
# machine (bench/RESULTS.md, session 20), and ctest runs one test at a time (the cpu test preset), so no core is
# shared. Each property value is one word: gtest_discover_tests flattens its PROPERTIES into one
# list, so a value that is itself a list ("A=1;B=2") would be cut into property names.
# PRE_TEST discovery: a cross-compiled (CUDA) build never runs the binary at build time.
gtest_discover_tests(segforce_tests DISCOVERY_MODE PRE_TEST TEST_SUFFIX ".t2"
  PROPERTIES ENVIRONMENT OMP_NUM_THREADS=2 ENVIRONMENT_MODIFICATION OMP_PROC_BIND=set:false TIMEOUT 600
             ${SEGFORCE_DEVICE_TEST_LOCK})
gtest_discover_tests(segforce_tests DISCOVERY_MODE PRE_TEST TEST_SUFFIX ".t1"
  PROPERTIES ENVIRONMENT OMP_NUM_THREADS=1 ENVIRONMENT_MODIFICATION OMP_PROC_BIND=set:false TIMEOUT 600
             ${SEGFORCE_DEVICE_TEST_LOCK})

# The files segforce writes, read without segforce (docs/output-format.md): h5py and xml.etree
# with Debian's python3 (h5py, numpy), and ParaView's XDMF readers when pvpython is installed
# (Debian's paraview; not needed by CI). Not registered when those are missing, with a message.
# Debian's /usr/bin/python3 first; where it lacks them, the python3 on PATH (a virtual
# environment's, as on the GPU machines of bench/RESULTS.md, whose h5py is in a venv).
find_program(SEGFORCE_PYTHON3 NAMES python3 PATHS /usr/bin NO_DEFAULT_PATH)
set(_segforce_h5py 1)
if(SEGFORCE_PYTHON3)
  execute_process(COMMAND ${SEGFORCE_PYTHON3} -c "import h5py, numpy" RESULT_VARIABLE _segforce_h5py
    OUTPUT_QUIET ERROR_QUIET)
endif()
if(NOT _segforce_h5py EQUAL 0)
  find_program(SEGFORCE_PYTHON3_ON_PATH NAMES python3)
  if(SEGFORCE_PYTHON3_ON_PATH)
    execute_process(COMMAND ${SEGFORCE_PYTHON3_ON_PATH} -c "import h5py, numpy" RESULT_VARIABLE _segforce_h5py
      OUTPUT_QUIET ERROR_QUIET)
    if(_segforce_h5py EQUAL 0)
      set(SEGFORCE_PYTHON3 ${SEGFORCE_PYTHON3_ON_PATH})
    endif()
  endif()
endif()
# CampaignEndToEnd's figure check runs the same python (and skips where it lacks matplotlib).
if(SEGFORCE_PYTHON3)
  target_compile_definitions(segforce_tests PRIVATE SEGFORCE_PYTHON3_EXE="${SEGFORCE_PYTHON3}")
else()
  target_compile_definitions(segforce_tests PRIVATE SEGFORCE_PYTHON3_EXE="/usr/bin/python3")
endif()
if(SEGFORCE_PYTHON3 AND _segforce_h5py EQUAL 0)
  foreach(_t 2 1)
    add_test(NAME OutputFiles.H5pyAndXdmfSchema.t${_t}
      COMMAND ${SEGFORCE_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/output_files.py $<TARGET_FILE:segforce>
              ${CMAKE_CURRENT_BINARY_DIR}/output_files_t${_t})
    set_tests_properties(OutputFiles.H5pyAndXdmfSchema.t${_t} PROPERTIES TIMEOUT 600
      ENVIRONMENT "OMP_NUM_THREADS=${_t};OMP_PROC_BIND=false;OMP_WAIT_POLICY=PASSIVE" ${SEGFORCE_DEVICE_TEST_LOCK})
  endforeach()
  add_test(NAME Scripts.CombineReplicasInverseVarianceMean
    COMMAND ${SEGFORCE_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/combine_replicas_test.py
            ${PROJECT_SOURCE_DIR}/scripts/combine_replicas.py ${CMAKE_CURRENT_BINARY_DIR}/combine_replicas)
  set_tests_properties(Scripts.CombineReplicasInverseVarianceMean PROPERTIES TIMEOUT 60)
  add_test(NAME Scripts.IntruderHalvesForceChange
    COMMAND ${SEGFORCE_PYTHON3} ${CMAKE_CURRENT_SOURCE_DIR}/intruder_halves_test.py
            ${PROJECT_SOURCE_DIR}/scripts/intruder_halves.py ${CMAKE_CURRENT_BINARY_DIR}/intruder_halves)
  set_tests_properties(Scripts.IntruderHalvesForceChange PROPERTIES TIMEOUT 60)
else()
  message(STATUS "segforce: no python3 with h5py and numpy (/usr/bin, then PATH): the HDF5 / XDMF file checks are left out")
endif()
find_program(SEGFORCE_PVPYTHON pvpython)
if(SEGFORCE_PVPYTHON)
  add_test(NAME OutputFiles.ParaViewReadsXdmf
    COMMAND ${SEGFORCE_PVPYTHON} ${CMAKE_CURRENT_SOURCE_DIR}/xdmf_paraview.py $<TARGET_FILE:segforce>
            ${CMAKE_CURRENT_BINARY_DIR}/xdmf_paraview)
  set_tests_properties(OutputFiles.ParaViewReadsXdmf PROPERTIES TIMEOUT 600
    ENVIRONMENT "OMP_NUM_THREADS=1;OMP_PROC_BIND=false;OMP_WAIT_POLICY=PASSIVE" ${SEGFORCE_DEVICE_TEST_LOCK})
endif()
