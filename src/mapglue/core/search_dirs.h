// Folders the library searches for its installed model files (pipeline/model.h DefaultModelPath),
// added by whoever knows where an installation lives: the CMake package of an installed mapglue
// (through mapglue.h), the Python module (its own location).
// DefaultModelPath's order: $MAPGLUE_WEIGHTS, these folders, weights/ beside the program or its
// parent, PREFIX/share/mapglue/weights of an installed program (PREFIX/bin), the configured
// install prefix's, the source tree's weights/.
#pragma once

#include <string>
#include <vector>

namespace mapglue {

// Adds `dir` (a folder holding NAME.safetensors files) to the search, after the MAPGLUE_WEIGHTS
// environment variable and before the built-in folders. Thread-safe; duplicates are ignored.
void AddModelSearchDir(const std::string& dir);

// The folders added so far, in the order they were added.
std::vector<std::string> ModelSearchDirs();

}  // namespace mapglue
