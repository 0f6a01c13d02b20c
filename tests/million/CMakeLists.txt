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
# A million calls with singular values spread over up to 1e8 and nominals up to 1e4 times the limits:
# none refused, q̇ within 1e-7 of the reference or within what its conditioning makes of the QP's
# tolerance (fuzz/README.md, "The million-call run").
add_test(NAME million_calls_cond_1e8 COMMAND million_calls --seed=7 --max-cond=1e8 --max-request=1e4)
set_tests_properties(million_calls_cond_1e8 PROPERTIES LABELS long TIMEOUT 1800)
# Single episodes of cond(J) 1e8 runs that were refused: four with several rates at their limits whose
# fixing together was infeasible (seed 7, nullspace_pair), and two whose executed velocity missed a
# barrier row by the null-space part the modes solving in u leave in u (seed 7 equality, seed 11
# nullspace_pair; answered by the re-solve with every row held tighter). Each must be answered
# (--only: the episode of that call).
foreach(case 7:149478 7:152182 7:161472 7:184975 7:337262 11:453790)
  string(REPLACE ":" ";" parts ${case})
  list(GET parts 0 seed)
  list(GET parts 1 call)
  math(EXPR calls "${call} + 2")
  add_test(NAME million_calls_episode_${seed}_${call}
           COMMAND million_calls --calls=${calls} --seed=${seed} --max-cond=1e8 --max-request=1e4 --only=${call})
endforeach()
