// Modality-robust structure features shared by the dense aligners (align/refine_homography.h) and
// the annotation tools (annotate/refine.h): what a map and a photo of the same ground have in common
// is where their edges run, not their colours or which side of an edge is brighter.
#pragma once

#include <opencv2/core.hpp>

#include "mapglue/geometry/homography.h"

namespace mapglue {

// Per pixel structure features that survive the map/photo modality gap: the gradient orientation
// in doubled-angle form (so an edge that is bright-to-dark in the map and dark-to-bright in the
// photo gives the same feature), weighted by a saturating gradient magnitude (strong edges count,
// faint texture much less), then smoothed. `image`: 8-bit gray or RGB. `sigma`: Gaussian smoothing
// before the gradients; `blur`: Gaussian smoothing of the features (px, 0 = none). CV_32FC2, each
// feature of norm <= 1.
cv::Mat StructureFeatures(const cv::Mat& image, double sigma, double blur);

// Border (px) of an image inside which StructureFeatures(image, sigma, blur) is shaped by the
// image edge (the blurs' extrapolation): samples and scores keep this far from it.
int StructureGuard(double sigma, double blur);

// Mean distance the four corners of an image of `size` move between two homographies.
double CornerShift(const Homography& a, const Homography& b, const cv::Size& size);

}  // namespace mapglue
