# A program using an installed mapglue:
#   cmake -S examples/cpp -B build-example -DCMAKE_PREFIX_PATH=<mapglue's install prefix>
#   cmake --build build-example && build-example/match_pair a.png b.png
cmake_minimum_required(VERSION 3.18)
project(mapglue_example LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(mapglue 0.1 REQUIRED)
add_executable(match_pair match_pair.cc)
target_link_libraries(match_pair PRIVATE mapglue::mapglue)
