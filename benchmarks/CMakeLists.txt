find_package(benchmark REQUIRED)
add_executable(bench_filter bench_filter.cpp)
target_link_libraries(bench_filter PRIVATE rangeguard_filter_cases benchmark::benchmark)

# Profiling drivers for instruction counts (valgrind callgrind; docs/bench.md, "Profiling").
add_executable(profile_filter profile_filter.cpp)
target_link_libraries(profile_filter PRIVATE rangeguard_filter_cases)
add_executable(profile_qp profile_qp.cpp)
target_link_libraries(profile_qp PRIVATE rangeguard)
add_executable(clock_probe clock_probe.cpp)  # the clock rate this process gets (docs/bench.md)
if(RANGEGUARD_BUILD_TESTS)
  # As a user runs them: profile_filter writes its QPs, profile_qp solves them all.
  add_test(NAME profile_filter_writes_its_qps
           COMMAND profile_filter smooth 200 --dump-qps ${CMAKE_CURRENT_BINARY_DIR}/profile_qps.bin
                   --results ${CMAKE_CURRENT_BINARY_DIR}/profile_filter_results.bin)
  set_tests_properties(profile_filter_writes_its_qps PROPERTIES FIXTURES_SETUP profile_qps
                       PASS_REGULAR_EXPRESSION "200 calls: .* failures 0")
  add_test(NAME profile_qp_solves_the_dump COMMAND profile_qp ${CMAKE_CURRENT_BINARY_DIR}/profile_qps.bin 2)
  set_tests_properties(profile_qp_solves_the_dump PROPERTIES FIXTURES_REQUIRED profile_qps
                       PASS_REGULAR_EXPRESSION "200 QPs x 2 passes, .* not solved 0")
  add_test(NAME clock_probe_prints_its_numbers COMMAND clock_probe 1)
  set_tests_properties(clock_probe_prints_its_numbers PROPERTIES
                       PASS_REGULAR_EXPRESSION "steady_clock::now\\(\\): [0-9.]+ ns; dependent add: [0-9.]+ ns")
  add_test(NAME profile_qp_rejects_a_bad_file COMMAND profile_qp ${CMAKE_CURRENT_SOURCE_DIR}/CMakeLists.txt)
  set_tests_properties(profile_qp_rejects_a_bad_file PROPERTIES WILL_FAIL TRUE)
  # Bad arguments print the usage (and exit 2).
  add_test(NAME profile_qp_rejects_bad_passes COMMAND profile_qp ${CMAKE_CURRENT_BINARY_DIR}/profile_qps.bin 2x)
  set_tests_properties(profile_qp_rejects_bad_passes PROPERTIES FIXTURES_REQUIRED profile_qps
                       PASS_REGULAR_EXPRESSION "usage: profile_qp DUMP")
  add_test(NAME profile_qp_rejects_a_bad_sweep COMMAND profile_qp ${CMAKE_CURRENT_BINARY_DIR}/profile_qps.bin 1 --sweep 64k)
  set_tests_properties(profile_qp_rejects_a_bad_sweep PROPERTIES FIXTURES_REQUIRED profile_qps
                       PASS_REGULAR_EXPRESSION "usage: profile_qp DUMP")
  add_test(NAME profile_qp_sweeps_before_each_solve
           COMMAND profile_qp ${CMAKE_CURRENT_BINARY_DIR}/profile_qps.bin 1 --sweep 65536)
  set_tests_properties(profile_qp_sweeps_before_each_solve PROPERTIES FIXTURES_REQUIRED profile_qps
                       PASS_REGULAR_EXPRESSION "not solved 0, 65536 bytes swept before each solve")
  add_test(NAME profile_filter_rejects_bad_arguments COMMAND profile_filter smooth 12x)
  set_tests_properties(profile_filter_rejects_bad_arguments PROPERTIES
                       PASS_REGULAR_EXPRESSION "CALLS in 1..10000000, M in 3..100 and N in 1..100 are required")
  add_test(NAME clock_probe_rejects_bad_rounds COMMAND clock_probe 5x)
  set_tests_properties(clock_probe_rejects_bad_rounds PROPERTIES PASS_REGULAR_EXPRESSION "usage: clock_probe")
  # An output file that cannot be written is reported (exit 2), not skipped.
  add_test(NAME profile_qp_reports_an_unwritable_results_file
           COMMAND profile_qp ${CMAKE_CURRENT_BINARY_DIR}/profile_qps.bin 1 --results ${CMAKE_CURRENT_BINARY_DIR}/no/such/dir/r.bin)
  set_tests_properties(profile_qp_reports_an_unwritable_results_file PROPERTIES FIXTURES_REQUIRED profile_qps
                       PASS_REGULAR_EXPRESSION "cannot write .*no/such/dir/r.bin")
  add_test(NAME profile_filter_reports_an_unwritable_results_file
           COMMAND profile_filter smooth 10 --results ${CMAKE_CURRENT_BINARY_DIR}/no/such/dir/r.bin)
  set_tests_properties(profile_filter_reports_an_unwritable_results_file PROPERTIES
                       PASS_REGULAR_EXPRESSION "cannot write .*no/such/dir/r.bin")
  # --results: the first pass's outputs, the same whatever the number of passes (bitwise comparisons).
  add_test(NAME profile_qp_writes_results
           COMMAND profile_qp ${CMAKE_CURRENT_BINARY_DIR}/profile_qps.bin 1 --results ${CMAKE_CURRENT_BINARY_DIR}/results1.bin)
  add_test(NAME profile_qp_writes_the_same_results
           COMMAND profile_qp ${CMAKE_CURRENT_BINARY_DIR}/profile_qps.bin 3 --results ${CMAKE_CURRENT_BINARY_DIR}/results3.bin)
  set_tests_properties(profile_qp_writes_results profile_qp_writes_the_same_results PROPERTIES
                       FIXTURES_REQUIRED profile_qps FIXTURES_SETUP profile_results)
  add_test(NAME profile_qp_results_agree COMMAND ${CMAKE_COMMAND} -E compare_files
           ${CMAKE_CURRENT_BINARY_DIR}/results1.bin ${CMAKE_CURRENT_BINARY_DIR}/results3.bin)
  set_tests_properties(profile_qp_results_agree PROPERTIES FIXTURES_REQUIRED profile_results)
endif()
