# A separate project that uses the installed package, as a user would.
cmake_minimum_required(VERSION 3.18)
project(rangeguard_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
find_package(rangeguard REQUIRED COMPONENTS robot)
add_executable(consumer main.cpp)
target_link_libraries(consumer PRIVATE rangeguard::rangeguard rangeguard::robot)
