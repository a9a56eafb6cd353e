// Helpers shared by the files of pipeline/ (not installed API).
#pragma once

#include "mapglue/io/image.h"

namespace mapglue {

// Throws Error naming the image (its file when known) when it is too small to extract from.
void RequireMatchable(const Image& image, const char* which);

}  // namespace mapglue
