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

# The installed tree with find_package(mapglue): examples/cpp built against it and run on a pair.
set(MAPGLUE_INSTALL_TEST_PAIR ${MAPGLUE_SHARED_DIR}/data/srif/Optical-Map/pair1_1.jpg
    ${MAPGLUE_SHARED_DIR}/data/srif/Optical-Map/pair1_2.jpg)
list(GET MAPGLUE_INSTALL_TEST_PAIR 0 image0)
list(GET MAPGLUE_INSTALL_TEST_PAIR 1 image1)
add_test(NAME install.find_package
         COMMAND ${CMAKE_COMMAND} -DBUILD_DIR=${CMAKE_BINARY_DIR} -DSOURCE_DIR=${CMAKE_SOURCE_DIR}
                 -DWORK_DIR=${CMAKE_BINARY_DIR}/install-test -DIMAGE0=${image0} -DIMAGE1=${image1}
                 "-DPYTHON=$<$<TARGET_EXISTS:mapglue_python>:/usr/bin/python3>"
                 -P ${CMAKE_CURRENT_SOURCE_DIR}/install_test.cmake)
set_tests_properties(install.find_package PROPERTIES TIMEOUT 900 ENVIRONMENT "OMP_NUM_THREADS=1")
if(NOT EXISTS ${image0})
  set_tests_properties(install.find_package PROPERTIES DISABLED TRUE)
endif()
