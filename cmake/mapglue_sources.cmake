# Source lists and the torch precompiled header.
#
# libtorch's headers cost seconds per translation unit, so only files that include a torch header
# use the precompiled one; every other file compiles without it.

file(GLOB_RECURSE MAPGLUE_LIB_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/src/mapglue/*.cc)
file(GLOB MAPGLUE_APP_SOURCES CONFIGURE_DEPENDS ${CMAKE_SOURCE_DIR}/apps/mapglue/*.cc)

# Adds <torch/torch.h> as a precompiled header to TARGET, used only by its sources that include
# a torch header (a line starting with `#include <torch/`).
function(mapglue_torch_pch target)
  get_target_property(sources ${target} SOURCES)
  set(uses_torch FALSE)
  foreach(src IN LISTS sources)
    file(STRINGS "${src}" torch_lines REGEX "^#include <torch/")
    if(torch_lines)
      set(uses_torch TRUE)
    else()
      set_source_files_properties(${src} TARGET_DIRECTORY ${target} PROPERTIES SKIP_PRECOMPILE_HEADERS ON)
    endif()
  endforeach()
  if(uses_torch)
    if(target STREQUAL "mapglue")
      target_precompile_headers(${target} PRIVATE <torch/torch.h>)
    else()
      # One precompiled header for the whole build (building it costs about a minute).
      target_precompile_headers(${target} REUSE_FROM mapglue)
    endif()
  endif()
endfunction()
