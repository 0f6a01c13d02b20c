find_package(GTest REQUIRED)
include(GoogleTest)

# One test executable per public header. Random tests read --count=N and --seed=S
# (see test_main.cpp); ctest runs them with the defaults, or with RANGEGUARD_TEST_ARGS (e.g.
# --count=20 for the sanitizer build of scripts/run-cpp-checks, where the brute-force references
# of the default counts would take many minutes).
set(RANGEGUARD_TEST_ARGS "" CACHE STRING "Extra arguments for every GoogleTest case run by ctest (e.g. --count=20)")
add_library(rangeguard_test_main STATIC test_main.cpp alloc_counter.cpp test_reference.cpp test_scenario.cpp)
target_link_libraries(rangeguard_test_main PUBLIC rangeguard GTest::gtest)
target_include_directories(rangeguard_test_main PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})

foreach(name status qp range_basis barriers safety_filter joint_space_filter joint_velocity_bounds se3 bad_input
    configuration_filter recovery singularity joint_command_limits command_check)
  add_executable(test_${name} test_${name}.cpp)
  target_link_libraries(test_${name} PRIVATE rangeguard_test_main)
  gtest_discover_tests(test_${name} DISCOVERY_TIMEOUT 60 EXTRA_ARGS ${RANGEGUARD_TEST_ARGS})
endforeach()
# The Panda's published joint limits, the data file the Python package ships (the environment variable of the same
# name overrides the path).
target_compile_definitions(test_joint_command_limits PRIVATE
  RANGEGUARD_PANDA_JOINT_LIMITS_DEFAULT="${PROJECT_SOURCE_DIR}/python/rangeguard/data/panda_joint_limits.yaml")
# The QP solver's SIMD kernels (a private header, src/simd/qp_kernels.hpp) against their scalar references.
add_executable(test_simd_qp_kernels test_simd_qp_kernels.cpp)
target_link_libraries(test_simd_qp_kernels PRIVATE rangeguard_test_main)
target_include_directories(test_simd_qp_kernels PRIVATE ${PROJECT_SOURCE_DIR}/src)
gtest_discover_tests(test_simd_qp_kernels DISCOVERY_TIMEOUT 60 EXTRA_ARGS ${RANGEGUARD_TEST_ARGS})
# Configuration barriers are core (Eigen only); their test sits with the robot layer's tests.
add_executable(test_configuration_barriers robot/test_configuration_barriers.cpp)
target_link_libraries(test_configuration_barriers PRIVATE rangeguard_test_main)
gtest_discover_tests(test_configuration_barriers DISCOVERY_TIMEOUT 60 EXTRA_ARGS ${RANGEGUARD_TEST_ARGS})
# The bad-input suite runs filters from several threads (Busy detection, concurrent RangeBasis readers).
find_package(Threads REQUIRED)
target_link_libraries(test_bad_input PRIVATE Threads::Threads)

# The SIMD kernels of src/simd/ against their scalar references (private headers of the core).
add_executable(test_simd_kernels test_simd_kernels.cpp)
target_link_libraries(test_simd_kernels PRIVATE rangeguard_test_main)
target_include_directories(test_simd_kernels PRIVATE ${PROJECT_SOURCE_DIR}/src)
gtest_discover_tests(test_simd_kernels DISCOVERY_TIMEOUT 60 EXTRA_ARGS ${RANGEGUARD_TEST_ARGS})

# The README's C++ quick start.
add_executable(test_quickstart test_quickstart.cpp)
target_link_libraries(test_quickstart PRIVATE rangeguard_test_main)
gtest_discover_tests(test_quickstart DISCOVERY_TIMEOUT 60)
