# ctest: installs the build into a fresh prefix, builds examples/cpp against it with
# find_package(mapglue), and runs it on a pair (the installed weights must be the ones found).
#   cmake -DBUILD_DIR=... -DSOURCE_DIR=... -DWORK_DIR=... -DIMAGE0=... -DIMAGE1=... -P install_test.cmake
file(REMOVE_RECURSE ${WORK_DIR})
set(prefix ${WORK_DIR}/prefix)

function(run)
  execute_process(COMMAND ${ARGN} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(NOT rc EQUAL 0)
    message(FATAL_ERROR "failed (${rc}): ${ARGN}\n${out}\n${err}")
  endif()
  set(out "${out}" PARENT_SCOPE)
  set(err "${err}" PARENT_SCOPE)
endfunction()

run(${CMAKE_COMMAND} --install ${BUILD_DIR} --prefix ${prefix})
foreach(f bin/mapglue include/mapglue/mapglue.h share/mapglue/weights/fastmapglue.safetensors)
  if(NOT EXISTS ${prefix}/${f})
    message(FATAL_ERROR "not installed: ${prefix}/${f}")
  endif()
endforeach()
file(GLOB_RECURSE config ${prefix}/*/mapglueConfig.cmake)
if(NOT config)
  message(FATAL_ERROR "no mapglueConfig.cmake under ${prefix}")
endif()

# examples/cpp compiles without libtorch's headers (only linked): mapglue.h must not include them.

run(${CMAKE_COMMAND} -S ${SOURCE_DIR}/examples/cpp -B ${WORK_DIR}/build -DCMAKE_PREFIX_PATH=${prefix}
    -DCMAKE_BUILD_TYPE=Release)
run(${CMAKE_COMMAND} --build ${WORK_DIR}/build -j2)
run(${WORK_DIR}/build/match_pair ${IMAGE0} ${IMAGE1})
if(NOT err MATCHES "default model: ${prefix}/share/mapglue/weights/fastmapglue.safetensors")
  message(FATAL_ERROR "the installed weights were not found first:\n${err}")
endif()
string(JSON success GET "${out}" success)
string(JSON method GET "${out}" method)
string(JSON winner GET "${out}" ensemble winner)
# The default is the fastmapglue+sift ensemble; on this map/aerial pair the learned member wins.
if(NOT success OR NOT method STREQUAL "fastmapglue+sift" OR NOT winner STREQUAL "fastmapglue")
  message(FATAL_ERROR "unexpected result:\n${out}")
endif()
# The installed CLI finds the same weights.
run(${prefix}/bin/mapglue match ${IMAGE0} ${IMAGE1} --method fastmapglue --rotations 1 --out ${WORK_DIR}/cli)
# The installed Python package (when it was built): importable from its packages folder alone,
# away from the checkout, and finding the installed weights.
if(PYTHON)
  file(GLOB_RECURSE init ${prefix}/lib/__init__.py)
  list(FILTER init INCLUDE REGEX "/mapglue/__init__.py$")
  if(NOT init)
    message(FATAL_ERROR "the Python package was built but not installed under ${prefix}/lib")
  endif()
  get_filename_component(package ${init} DIRECTORY)
  get_filename_component(packages ${package} DIRECTORY)
  execute_process(COMMAND ${CMAKE_COMMAND} -E env PYTHONPATH=${packages} ${PYTHON} -c
                          "import json, mapglue, mapglue.distributed; print(mapglue.__file__); r = mapglue.Matcher(rotations=1).match('${IMAGE0}', '${IMAGE1}'); print(json.loads(r.to_json())['options']['model'])"
                  WORKING_DIRECTORY ${WORK_DIR} RESULT_VARIABLE rc OUTPUT_VARIABLE out ERROR_VARIABLE err)
  if(NOT rc EQUAL 0 OR NOT out MATCHES "^${package}/__init__.py\n${prefix}/share/mapglue/weights/fastmapglue.safetensors")
    message(FATAL_ERROR "the installed Python package did not import or find its weights (${rc}):\n${out}\n${err}")
  endif()
endif()
message(STATUS "installed, built examples/cpp against ${prefix}, matched ${IMAGE0}")
file(REMOVE_RECURSE ${WORK_DIR})
