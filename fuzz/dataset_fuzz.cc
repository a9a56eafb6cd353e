// libFuzzer target: the dataset readers' parsers (data/dataset.h, data/ground_truth_file.h). The
// first byte chooses: a csv: list (rows image0,image1[,9 numbers]; the images a.png and b.png
// exist beside it), a ground-truth file of 6 or 9 numbers, a 3x3 homography text, or a --pairs
// selection ("1-3,7") over ten pairs. Bad input must be an Error, never a crash or another exception.
#include <cstddef>
#include <cstdint>
#include <fstream>
#include <string>

#include "fuzz_util.h"
#include "mapglue/core/error.h"
#include "mapglue/data/dataset.h"
#include "mapglue/data/ground_truth_file.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace mapglue;
  if (size == 0) return 0;
  const uint8_t mode = data[0] % 5;
  ++data, --size;
  static const bool images = [] {
    for (const char* name : {"a.png", "b.png"}) std::ofstream(fuzz::WorkDir() / name) << "x";
    return true;
  }();
  (void)images;
  try {
    if (mode == 0) {
      const std::string path = fuzz::WriteInput("list.csv", data, size);
      const Dataset d = OpenDataset("csv:" + path);
      if (d.pairs.empty()) __builtin_trap();  // an empty list is an Error
    } else if (mode == 1 || mode == 2) {
      const std::string path = fuzz::WriteInput("gt.txt", data, size);
      const auto numbers = ReadGroundTruthNumbers(path, mode == 1 ? 6 : 9);
      if (numbers.size() != (mode == 1 ? 6u : 9u)) __builtin_trap();
    } else if (mode == 3) {
      const std::string path = fuzz::WriteInput("H.txt", data, size);
      (void)ReadHomographyText(path);
    } else {
      Dataset d;
      d.kind = "csv";
      for (int i = 0; i < 10; ++i) d.pairs.push_back({"p" + std::to_string(i), "a.png", "b.png"});
      const Dataset s = SelectPairs(d, std::string(reinterpret_cast<const char*>(data), size));
      if (s.pairs.size() > d.pairs.size()) __builtin_trap();
    }
  } catch (const Error&) {
  }
  return 0;
}
