// Sub-pixel match positions from a model's fine matching head (FineNet, features/superpoint.h).
// Torch-free header.
#pragma once

#include <opencv2/core.hpp>
#include <vector>

#include "mapglue/features/features.h"

namespace mapglue {

// Moves (*points1)[i], match i's point in image1 (its keypoint, or where a coarser refinement put
// it), to the soft-argmax of the similarity between image0's fine feature at points0[i] and
// image1's fine features over the 15 x 15 pixel window around it (WindowCorrelation at
// features1.fine_temperature; the feature and the window are read at the points' nearest network
// pixels). Needs Features::fine in both (a model with a fine head); otherwise nothing changes and
// it returns false.
bool RefineMatchesFine(const Features& features0, const Features& features1, const std::vector<cv::Point2f>& points0,
                       std::vector<cv::Point2f>* points1);

// The fine readout both ways: image1's point moves by half of its move towards image0's feature
// (RefineMatchesFine), image0's by half of its move towards image1's. If H is locally affine and
// p1 + d1 = H(p0), p0 + d0 = H^-1(p1), then H(p0 + d0 / 2) = p1 + d1 / 2: the two half-moved
// points correspond as well as either one-way pair, and the pair's error is the mean of two
// readouts from different features. Returns false (nothing moves) without fine maps.
bool RefineMatchesFineBothWays(const Features& features0, const Features& features1,
                               std::vector<cv::Point2f>* points0, std::vector<cv::Point2f>* points1);

}  // namespace mapglue
