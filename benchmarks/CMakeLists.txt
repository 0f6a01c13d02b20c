find_package(benchmark REQUIRED)
add_executable(bench_filter bench_filter.cpp)
target_link_libraries(bench_filter PRIVATE rangeguard_filter_cases benchmark::benchmark)
