# The `mapglue` Python module (MAPGLUE_BUILD_PYTHON): built when Python's headers and pybind11 are found (Debian:
# python3-dev, pybind11-dev; python3-numpy to use it). Usable from the build tree with
# PYTHONPATH=build/python; `cmake --install` puts it in the interpreter's packages (below).
# Debian's NumPy and pybind11 are for Debian's interpreter: prefer it to another python3 on PATH.
if(NOT DEFINED Python3_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python3_EXECUTABLE /usr/bin/python3)
endif()
find_package(Python3 COMPONENTS Interpreter Development.Module)
if(Python3_FOUND)
  find_package(pybind11 CONFIG QUIET)
endif()
if(NOT Python3_FOUND OR NOT pybind11_FOUND)
  message(STATUS "mapglue: no Python module (needs python3-dev and pybind11-dev)")
  return()
endif()
execute_process(COMMAND ${Python3_EXECUTABLE} -c "import numpy" RESULT_VARIABLE numpy_missing
                OUTPUT_QUIET ERROR_QUIET)
if(numpy_missing)
  message(STATUS "mapglue: no Python module (${Python3_EXECUTABLE} has no numpy; install python3-numpy, "
                 "or pass -DPython3_EXECUTABLE=/usr/bin/python3)")
  return()
endif()
message(STATUS "mapglue: Python module for ${Python3_EXECUTABLE} (pybind11 ${pybind11_VERSION})")

# The package `mapglue`: the extension mapglue/_core and the Python files beside it, laid out in
# build/python as they are installed, so PYTHONPATH=build/python imports the build tree's.
pybind11_add_module(mapglue_python MODULE mapglue_module.cc register_module.cc)
set_target_properties(mapglue_python PROPERTIES OUTPUT_NAME _core
                                                LIBRARY_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/python/mapglue)
target_compile_definitions(mapglue_python PRIVATE MAPGLUE_MODULE_VERSION="${PROJECT_VERSION}")
target_link_libraries(mapglue_python PRIVATE mapglue)
set(MAPGLUE_PYTHON_FILES mapglue/__init__.py mapglue/distributed.py)
set(copied)
foreach(f ${MAPGLUE_PYTHON_FILES})
  add_custom_command(OUTPUT ${CMAKE_BINARY_DIR}/python/${f}
                     COMMAND ${CMAKE_COMMAND} -E copy_if_different ${CMAKE_CURRENT_SOURCE_DIR}/${f}
                             ${CMAKE_BINARY_DIR}/python/${f}
                     DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${f})
  list(APPEND copied ${CMAKE_BINARY_DIR}/python/${f})
endforeach()
add_custom_target(mapglue_python_files ALL DEPENDS ${copied})
add_dependencies(mapglue_python mapglue_python_files)

# Where `cmake --install` puts the package: the interpreter's own folder for PREFIX (Debian:
# PREFIX/lib/python3.X/dist-packages, on sys.path for /usr/local; elsewhere site-packages).
if(EXISTS /usr/lib/python3/dist-packages)
  set(site dist-packages)
else()
  set(site site-packages)
endif()
set(MAPGLUE_PYTHON_PACKAGES_DIR lib/python${Python3_VERSION_MAJOR}.${Python3_VERSION_MINOR}/${site}
    CACHE STRING "Where `cmake --install` puts the Python package mapglue (relative to the prefix)")
install(TARGETS mapglue_python LIBRARY DESTINATION ${MAPGLUE_PYTHON_PACKAGES_DIR}/mapglue)
install(FILES ${MAPGLUE_PYTHON_FILES} DESTINATION ${MAPGLUE_PYTHON_PACKAGES_DIR}/mapglue)
# The installed package finds the weights at PREFIX/share/mapglue/weights from its own folder.
file(RELATIVE_PATH MAPGLUE_PYTHON_TO_WEIGHTS /prefix/${MAPGLUE_PYTHON_PACKAGES_DIR}/mapglue
     /prefix/${CMAKE_INSTALL_DATADIR}/mapglue/weights)
target_compile_definitions(mapglue_python PRIVATE MAPGLUE_PYTHON_TO_WEIGHTS="${MAPGLUE_PYTHON_TO_WEIGHTS}")

if(MAPGLUE_BUILD_TESTS)
  add_test(NAME python.mapglue
           COMMAND ${Python3_EXECUTABLE} -m unittest discover -v -s ${CMAKE_CURRENT_SOURCE_DIR}/tests -p "test_*.py")
  set_tests_properties(python.mapglue PROPERTIES
    ENVIRONMENT "PYTHONPATH=${CMAKE_BINARY_DIR}/python;MAPGLUE_CLI=$<TARGET_FILE:mapglue_cli>;MAPGLUE_SHARED_DIR=${MAPGLUE_SHARED_DIR};OMP_NUM_THREADS=1"
    TIMEOUT 900)
endif()
