# The million-call run: random filter calls against an independent reference.
# ctest runs it with the default 10^6 calls (test name million_calls; label "long").
add_executable(million_calls million_calls.cpp ${PROJECT_SOURCE_DIR}/tests/cpp/test_reference.cpp)
target_include_directories(million_calls PRIVATE ${CMAKE_CURRENT_SOURCE_DIR} ${PROJECT_SOURCE_DIR}/tests/checks
                           ${PROJECT_SOURCE_DIR}/tests/cpp)
target_link_libraries(million_calls PRIVATE rangeguard)
add_test(NAME million_calls COMMAND million_calls)
set_tests_properties(million_calls PROPERTIES LABELS long TIMEOUT 1800)
# The same contract with nominals up to 1e4 times what the joint-rate limits allow (the saturated answer,
# never a refusal), and with near-singular J within the rank as well (singular values spread over up to
# 1e6). Beyond 1e6 see fuzz/README.md, "The million-call run".
add_test(NAME million_calls_requests COMMAND million_calls --calls=200000 --max-request=1e4)
set_tests_properties(million_calls_requests PROPERTIES LABELS long TIMEOUT 1800)
add_test(NAME million_calls_near_singular COMMAND million_calls --calls=100000 --max-cond=1e6 --max-request=1e4)
set_tests_properties(million_calls_near_singular PROPERTIES LABELS long TIMEOUT 1800)
# Single episodes of the cond(J) 1e8 run that were refused (nullspace_pair, several rates at their
# limits, fixing them together infeasible): each must be answered (--only: the episode of that call).
foreach(call 149478 152182 161472 184975)
  math(EXPR calls "${call} + 2")
  add_test(NAME million_calls_episode_${call}
           COMMAND million_calls --calls=${calls} --seed=7 --max-cond=1e8 --max-request=1e4 --only=${call})
endforeach()
