find_package(benchmark REQUIRED)
add_executable(bench_filter bench_filter.cpp)
target_link_libraries(bench_filter PRIVATE rangeguard_filter_cases benchmark::benchmark)

# Profiling drivers for instruction counts (valgrind callgrind; docs/bench.md, "Issue 13").
add_executable(profile_filter profile_filter.cpp)
target_link_libraries(profile_filter PRIVATE rangeguard_filter_cases)
add_executable(profile_qp profile_qp.cpp)
target_link_libraries(profile_qp PRIVATE rangeguard)
if(RANGEGUARD_BUILD_TESTS)
  # As a user runs them: profile_filter writes its QPs, profile_qp solves them all.
  add_test(NAME profile_filter_writes_its_qps
           COMMAND profile_filter smooth 200 --dump-qps ${CMAKE_CURRENT_BINARY_DIR}/profile_qps.bin)
  set_tests_properties(profile_filter_writes_its_qps PROPERTIES FIXTURES_SETUP profile_qps
                       PASS_REGULAR_EXPRESSION "200 calls: .* failures 0")
  add_test(NAME profile_qp_solves_the_dump COMMAND profile_qp ${CMAKE_CURRENT_BINARY_DIR}/profile_qps.bin 2)
  set_tests_properties(profile_qp_solves_the_dump PROPERTIES FIXTURES_REQUIRED profile_qps
                       PASS_REGULAR_EXPRESSION "200 QPs x 2 passes, .* not solved 0")
  add_test(NAME profile_qp_rejects_a_bad_file COMMAND profile_qp ${CMAKE_CURRENT_SOURCE_DIR}/CMakeLists.txt)
  set_tests_properties(profile_qp_rejects_a_bad_file PROPERTIES WILL_FAIL TRUE)
endif()
