cmake_minimum_required(VERSION 3.18)
project(mapglue VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

option(MAPGLUE_BUILD_TESTS "Build the GoogleTest suites" ON)
option(MAPGLUE_BUILD_BENCH "Build the benchmark programs under bench/" ON)
option(MAPGLUE_WERROR "Treat warnings as errors" OFF)

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  # Precompiled headers need these sloppiness settings for ccache to cache the files using them.
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CMAKE_COMMAND} -E env
      CCACHE_SLOPPINESS=pch_defines,time_macros,include_file_mtime,include_file_ctime ${CCACHE_PROGRAM})
endif()

find_package(Torch REQUIRED)
find_package(OpenCV REQUIRED COMPONENTS core imgproc imgcodecs features2d calib3d)
find_package(GDAL REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(CLI11 REQUIRED)
find_package(Threads REQUIRED)

add_compile_options(-Wall -Wextra)
if(MAPGLUE_WERROR)
  add_compile_options(-Werror)
endif()

include(cmake/mapglue_sources.cmake)

# Shared data beside the checkout (datasets, fixtures); tests skip when it is absent.
set(MAPGLUE_SHARED_DIR "${CMAKE_SOURCE_DIR}/../shared" CACHE PATH "Folder with data/ and fixtures/")

add_library(mapglue STATIC ${MAPGLUE_LIB_SOURCES})
target_include_directories(mapglue PUBLIC ${CMAKE_SOURCE_DIR}/src)
target_link_libraries(mapglue PUBLIC ${OpenCV_LIBS} nlohmann_json::nlohmann_json
                      PRIVATE ${TORCH_LIBRARIES} GDAL::GDAL Threads::Threads)
target_compile_definitions(mapglue PRIVATE MAPGLUE_VERSION="${PROJECT_VERSION}" MAPGLUE_SOURCE_DIR="${CMAKE_SOURCE_DIR}")
mapglue_torch_pch(mapglue)

add_executable(mapglue_cli ${MAPGLUE_APP_SOURCES})
set_target_properties(mapglue_cli PROPERTIES OUTPUT_NAME mapglue RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR})
target_link_libraries(mapglue_cli PRIVATE mapglue ${TORCH_LIBRARIES} CLI11::CLI11)
target_compile_definitions(mapglue_cli PRIVATE MAPGLUE_SHARED_DIR="${MAPGLUE_SHARED_DIR}")
mapglue_torch_pch(mapglue_cli)

if(MAPGLUE_BUILD_TESTS)
  enable_testing()
  add_subdirectory(tests)
endif()
if(MAPGLUE_BUILD_BENCH)
  add_subdirectory(bench)
endif()
