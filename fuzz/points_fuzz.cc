// libFuzzer target: the control-point reader of `annotate coarse` (annotate/coarse.h): a CSV of
// x_src,y_src,x_ref,y_ref or a QGIS Georeferencer .points file. The first byte chooses the file's
// extension and whether a reference geotransform converts the map coordinates. Bad input must be an
// Error naming the file, never a crash or another exception.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <vector>

#include "fuzz_util.h"
#include "mapglue/annotate/coarse.h"
#include "mapglue/core/error.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace mapglue;
  if (size == 0) return 0;
  const uint8_t mode = data[0];
  ++data, --size;
  const std::string path = fuzz::WriteInput((mode & 1) ? "gcp.points" : "gcp.csv", data, size);
  std::vector<double> geotransform;
  if (mode & 2) geotransform = {500000, 0.5, 0, 4000000, 0, -0.5};
  try {
    bool qgis = false;
    const auto points = ReadControlPoints(path, geotransform, &qgis);
    if (points.empty()) __builtin_trap();  // no point is an Error
    if ((mode & 1) && !qgis) __builtin_trap();  // a .points file is read as QGIS's or refused
  } catch (const Error&) {
  }
  return 0;
}
