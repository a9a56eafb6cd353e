#include "mapglue/data/ground_truth_file.h"

#include <fstream>
#include <iomanip>
#include <sstream>

#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "mapglue/core/text.h"

namespace mapglue {

std::vector<double> ReadGroundTruthNumbers(const std::string& path, size_t count) {
  std::ifstream in(path);
  Require(in.good(), "cannot read ground truth file ", path);
  std::vector<std::string> tokens;
  for (std::string token; in >> token;) tokens.push_back(token);
  Require(tokens.size() == count, "ground truth file ", path, ": expected ", count, " numbers, found ",
          tokens.size());
  std::vector<double> values(count);
  for (size_t i = 0; i < count; ++i)
    Require(ParseDouble(Trim(tokens[i]), &values[i]), "ground truth file ", path, ": number ", i + 1, " ('",
            tokens[i], "') is not a number");
  return values;
}

Homography ReadHomographyText(const std::string& path) {
  const std::vector<double> v = ReadGroundTruthNumbers(path, 9);
  const Homography h(v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8]);
  Require(IsFinite(h), path, ": the homography is non-finite or singular");
  return h;
}

void WriteHomographyText(const std::string& path, const Homography& h) {
  std::ostringstream os;
  os << std::setprecision(15);
  for (int r = 0; r < 3; ++r) os << h(r, 0) << " " << h(r, 1) << " " << h(r, 2) << "\n";
  WriteTextAtomically(path, os.str());
}

}  // namespace mapglue
