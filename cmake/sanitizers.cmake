# RANGEGUARD_SANITIZE: a comma-separated list of sanitizers for every target of this build
# (e.g. "address,undefined"; empty = none). GCC and Clang. Any sanitizer report aborts the
# program (-fno-sanitize-recover=all), so a test that triggers one fails.
set(RANGEGUARD_SANITIZE "" CACHE STRING "Sanitizers for every target, e.g. address,undefined (empty = none)")
if(RANGEGUARD_SANITIZE)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "GNU|Clang")
    message(FATAL_ERROR "RANGEGUARD_SANITIZE needs GCC or Clang, not ${CMAKE_CXX_COMPILER_ID}")
  endif()
  add_compile_options(-fsanitize=${RANGEGUARD_SANITIZE} -fno-sanitize-recover=all -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=${RANGEGUARD_SANITIZE})
  message(STATUS "rangeguard: sanitizers ${RANGEGUARD_SANITIZE}")
endif()

# RANGEGUARD_BUILD_FUZZERS: the libFuzzer harnesses of fuzz/ (Clang only). Every target of the
# build is instrumented for coverage (-fsanitize=fuzzer-no-link) so that libFuzzer sees inside
# the library; combine with RANGEGUARD_SANITIZE=address,undefined.
option(RANGEGUARD_BUILD_FUZZERS "Build the libFuzzer harnesses in fuzz/ (Clang only)" OFF)
if(RANGEGUARD_BUILD_FUZZERS)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "RANGEGUARD_BUILD_FUZZERS needs Clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()
