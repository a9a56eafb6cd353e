# libFuzzer targets (MAPGLUE_FUZZ=ON; clang only). Each compiles the parser sources it fuzzes itself,
# with the fuzzer's coverage instrumentation and AddressSanitizer + UndefinedBehaviorSanitizer, so
# that a fuzz build needs neither the whole library nor its tests. Run them with
# scripts/fuzz.sh TARGET SECONDS (seed corpora in fuzz/corpus/TARGET).
if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
  message(FATAL_ERROR "MAPGLUE_FUZZ needs clang (libFuzzer): configure with -DCMAKE_CXX_COMPILER=clang++")
endif()

set(MAPGLUE_FUZZ_FLAGS -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer -g)
set(src ${PROJECT_SOURCE_DIR}/src/mapglue)

# mapglue_fuzzer(NAME SOURCES... [LIBS libs...]): the executable fuzz_NAME from NAME_fuzz.cc.
function(mapglue_fuzzer name)
  cmake_parse_arguments(F "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(fuzz_${name} ${name}_fuzz.cc ${F_SOURCES})
  target_include_directories(fuzz_${name} PRIVATE ${PROJECT_SOURCE_DIR}/src ${PROJECT_BINARY_DIR}/generated
                                                  ${CMAKE_CURRENT_SOURCE_DIR})
  target_compile_options(fuzz_${name} PRIVATE ${MAPGLUE_FUZZ_FLAGS} -Wno-error)
  target_link_options(fuzz_${name} PRIVATE ${MAPGLUE_FUZZ_FLAGS})
  target_link_libraries(fuzz_${name} PRIVATE nlohmann_json::nlohmann_json ${F_LIBS})
  set_target_properties(fuzz_${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${PROJECT_BINARY_DIR}/fuzz)
  list(APPEND MAPGLUE_FUZZERS fuzz_${name})
  set(MAPGLUE_FUZZERS ${MAPGLUE_FUZZERS} PARENT_SCOPE)
endfunction()

mapglue_fuzzer(safetensors SOURCES ${src}/core/safetensors.cc ${src}/core/files.cc)
mapglue_fuzzer(torch_checkpoint
               SOURCES ${src}/core/torch_checkpoint.cc ${src}/core/torch_util.cc ${src}/core/safetensors.cc
                       ${src}/core/files.cc
               LIBS ${TORCH_LIBRARIES} ${OpenCV_LIBS})
mapglue_fuzzer(dataset
               SOURCES ${src}/data/dataset.cc ${src}/data/ground_truth_file.cc ${src}/core/files.cc
                       ${src}/geometry/homography.cc
               LIBS ${OpenCV_LIBS})
mapglue_fuzzer(points
               SOURCES ${src}/annotate/coarse.cc ${src}/geometry/estimator.cc ${src}/geometry/homography.cc
                       ${src}/io/raster.cc ${src}/io/image.cc ${src}/io/pixel_conversion.cc ${src}/core/files.cc
               LIBS ${OpenCV_LIBS} GDAL::GDAL)
mapglue_fuzzer(config SOURCES ${src}/pipeline/model_config.cc ${src}/matcher/matcher_config.cc LIBS ${OpenCV_LIBS})
add_custom_target(fuzzers DEPENDS ${MAPGLUE_FUZZERS})
