# The benchmarks (see bench/README.md), each with a tiny run under ctest (--small, a few s) so
# that the harness itself stays working.
function(segforce_add_bench name source test)
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE segforce_core segforce_warnings)
  if(SEGFORCE_TESTS)
    add_test(NAME ${test} COMMAND ${name} --small)
    set_tests_properties(${test} PROPERTIES ENVIRONMENT "OMP_NUM_THREADS=2;OMP_PROC_BIND=false" TIMEOUT 300
      ${SEGFORCE_DEVICE_TEST_LOCK})
  endif()
endfunction()

# segforce_bench: engine throughput on a dense packing (500 spheres, 40 timed steps with --small).
segforce_add_bench(segforce_bench bench_packing.cpp bench.packing.small)
# segforce_bench_phase_b: phase B of S tiny intruder members in one engine (S = 1, 4 with --small).
segforce_add_bench(segforce_bench_phase_b bench_phase_b.cpp bench.phase_b.small)
