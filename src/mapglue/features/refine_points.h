// Sub-cell refinement of matched keypoints against the dense descriptor map of image1.
//
// SuperPoint's descriptors live on 8 x 8 cells, and a collapsed detector puts every keypoint at
// the same pixel of its cell, so a match can be up to about 5 px from the true correspondence
// before any estimation. Here each matched point of image1 is moved to the peak of the
// similarity between image0's descriptor of the match and image1's cell descriptors around it:
// the best of the 3 x 3 cells around the point, then a separable parabola through that cell and
// its neighbours for the sub-cell offset. Torch-free.
#pragma once

#include <opencv2/core.hpp>
#include <vector>

#include "mapglue/features/features.h"
#include "mapglue/matcher/matches.h"

namespace mapglue {

struct PointRefinementStats {
  int refined = 0;        // points moved
  double mean_move = 0;   // mean move of the refined points (image1 pixels)
};

// Refines (*points1)[i], the image1 keypoint of match i, in place. Needs features1.dense (a
// SuperPoint-type extractor) and float descriptors in features0 of its dimension; otherwise
// nothing changes. A point whose peak is not a clear maximum (flat similarities) is kept; no
// point moves further than `max_move_cells` cells.
PointRefinementStats RefineMatchPoints(const Features& features0, const Features& features1, const Matches& matches,
                                       std::vector<cv::Point2f>* points1, double max_move_cells = 1.0);

}  // namespace mapglue
