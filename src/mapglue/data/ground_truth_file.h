// Ground-truth text files of the datasets: whitespace-separated numbers.
//
// The 3 x 3 homography format (three lines of three numbers, row-major, 0-based pixels) is MapData's
// NNN/k/H_R_from_L.txt, written by the annotation tool and read by the MapData reader, and
// NIR-VIS-RS's GT_{i}.txt.
#pragma once

#include <string>
#include <vector>

#include "mapglue/geometry/homography.h"

namespace mapglue {

// Exactly `count` whitespace-separated numbers. Throws Error naming the file when it cannot be
// read, holds another count, or a token is not a number.
std::vector<double> ReadGroundTruthNumbers(const std::string& path, size_t count);

// A homography in the 3 x 3 format. Throws Error naming the file as above, or when the matrix is
// non-finite or singular.
Homography ReadHomographyText(const std::string& path);

// Writes `h` in the 3 x 3 format (15 significant digits), atomically.
void WriteHomographyText(const std::string& path, const Homography& h);

}  // namespace mapglue
