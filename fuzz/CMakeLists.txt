# libFuzzer harnesses, one per entry point (fuzz/README.md). Built with
#   cmake -S . -B build/fuzz -G Ninja -DCMAKE_CXX_COMPILER=clang++ -DRANGEGUARD_BUILD_FUZZERS=ON \
#         -DRANGEGUARD_SANITIZE=address,undefined
foreach(name safety_filter joint_space_filter qp range_basis joint_limits_yaml)
  add_executable(fuzz_${name} fuzz_${name}.cpp)
  target_include_directories(fuzz_${name} PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/tests/checks)
  target_compile_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  target_link_options(fuzz_${name} PRIVATE -fsanitize=fuzzer)
  target_link_libraries(fuzz_${name} PRIVATE rangeguard)
endforeach()
