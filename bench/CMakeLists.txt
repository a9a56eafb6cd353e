# Benchmark programs: run on demand, never by ctest.
find_package(benchmark REQUIRED)
file(GLOB MAPGLUE_BENCH_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/bench_*.cc)
foreach(src IN LISTS MAPGLUE_BENCH_SOURCES)
  get_filename_component(name ${src} NAME_WE)
  add_executable(${name} ${src})
  target_link_libraries(${name} PRIVATE mapglue ${TORCH_LIBRARIES} GDAL::GDAL benchmark::benchmark)
  mapglue_torch_pch(${name})
endforeach()
