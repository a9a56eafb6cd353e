// Sub-pixel match positions from a model's fine matching head (FineNet, features/superpoint.h).
// Torch-free header.
#pragma once

#include <opencv2/core.hpp>
#include <vector>

#include "mapglue/features/features.h"
#include "mapglue/matcher/matches.h"

namespace mapglue {

// Moves (*points1)[i], match i's point in image1 (its keypoint, or where a coarser refinement put
// it), to the soft-argmax of the similarity between image0's fine feature at its keypoint and
// image1's fine features over the 15 x 15 pixel window around it (WindowCorrelation at
// features1.fine_temperature, centred on the point's nearest network pixel). Needs
// Features::fine in both (a model with a fine head); otherwise nothing changes and it returns
// false.
bool RefineMatchesFine(const Features& features0, const Features& features1, const Matches& matches,
                       std::vector<cv::Point2f>* points1);

}  // namespace mapglue
