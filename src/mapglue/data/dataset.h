// Datasets of image pairs with ground truth, and the readers of the supported layouts.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "mapglue/geometry/homography.h"

namespace mapglue {

// One pair of images with its ground truth.
struct ImagePair {
  std::string name;    // unique within the dataset, e.g. "Optical-Map/pair5"
  std::string path0;   // the source image (the one the benchmark warps)
  std::string path1;   // the reference image
  // Maps pixels of image0 to pixels of image1 (0-based, full-resolution files); identity for an
  // aligned pair (aligned:, suffix:, a mapdata pair without H file, a csv row without numbers).
  Homography H_1_from_0 = Homography::eye();
};

struct Dataset {
  std::string kind;   // srif, nirvis, mapdata, aligned, suffix, csv
  std::string root;   // what the spec pointed at
  std::vector<ImagePair> pairs;
};

// Opens a dataset from a spec `KIND:PATH`:
//   srif:DIR                 SRIF group folder (pair{i}_1, pair{i}_2, gt_{i}.txt; 1-based affine)
//   nirvis:DIR               NIR-VIS-RS scene folder or the folder of scene folders
//                            (VIS_{i}, NIR_TF_{i}, GT_{i}.txt; 0-based 3x3, VIS -> NIR_TF)
//   mapdata:DIR              MapData layout NNN/k/L.*, NNN/k/R.*, NNN/k/H_R_from_L.txt (3x3 rows,
//                            0-based, L -> R). Without H_R_from_L.txt the pair is taken as aligned
//                            (identity ground truth); the annotation tool always writes the file.
//   aligned:DIR0,DIR1        two folders of aligned images with equal file names (identity)
//   suffix:DIR,SUF0,SUF1     one folder of aligned pairs X{SUF0}.ext / X{SUF1}.ext (identity)
//   csv:FILE                 rows image0,image1[,9 numbers of H_1_from_0 row-major, 0-based];
//                            paths relative to the CSV's folder; optional `image0,...` header line,
//                            blank lines and # comments skipped; no ground truth without the numbers
// Images: png, jpg, jpeg, tif, tiff, bmp (any case).
// Pairs come in a stable order (numeric where the layout numbers them). Throws Error naming
// the spec or file on any problem (unknown kind, missing folder, unreadable ground truth, no pairs).
Dataset OpenDataset(const std::string& spec);

// Keeps pairs by 1-based position: "121-150", "1,5,9-12". Throws Error on a malformed range.
Dataset SelectPairs(const Dataset& dataset, const std::string& ranges);

}  // namespace mapglue
