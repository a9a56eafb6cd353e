# One test program for all suites (one link against libtorch); ctest sees every test case.
find_package(GTest REQUIRED)
include(GoogleTest)

file(GLOB_RECURSE MAPGLUE_TEST_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cc)
add_executable(mapglue_tests ${MAPGLUE_TEST_SOURCES} test_util.cc)
target_link_libraries(mapglue_tests PRIVATE mapglue ${TORCH_LIBRARIES} GDAL::GDAL GTest::gtest GTest::gtest_main Threads::Threads)
target_include_directories(mapglue_tests PRIVATE ${CMAKE_CURRENT_SOURCE_DIR})
add_dependencies(mapglue_tests mapglue_cli)
mapglue_torch_pch(mapglue_tests)
gtest_discover_tests(mapglue_tests DISCOVERY_MODE PRE_TEST DISCOVERY_TIMEOUT 60
                     PROPERTIES ENVIRONMENT "OMP_NUM_THREADS=1")
