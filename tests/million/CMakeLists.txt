# The million-call run (issue 10): random filter calls against an independent reference.
# ctest runs it with the default 10^6 calls (test name million_calls; label "long").
add_executable(million_calls million_calls.cpp ${PROJECT_SOURCE_DIR}/tests/cpp/test_reference.cpp)
target_include_directories(million_calls PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/tests/checks
                           ${PROJECT_SOURCE_DIR}/tests/cpp)
target_link_libraries(million_calls PRIVATE rangeguard)
add_test(NAME million_calls COMMAND million_calls)
set_tests_properties(million_calls PROPERTIES LABELS long TIMEOUT 1800)
