// Accuracy measures of the paper's protocol (section V.A).
#pragma once

#include <opencv2/core.hpp>
#include <vector>

#include "mapglue/geometry/homography.h"

namespace mapglue {

// Mean distance between the four corners of an image of `size` mapped by `estimate` and by
// `truth`. Infinity when the estimate is not finite or maps a corner to infinity.
double MeanCornerError(const Homography& estimate, const Homography& truth, const cv::Size& size);

// Area under the recall-vs-error curve up to each threshold, divided by the threshold (in [0, 1]).
// Errors are sorted, the curve starts at (0, 0); infinite errors (failures) count in the recall's
// denominator. Empty input gives zeros.
std::vector<double> PoseAuc(std::vector<double> errors, const std::vector<double>& thresholds);

// Distances of matched points to the truth: |H_1_from_0 p0 - p1| per match.
std::vector<double> ReprojectionErrors(const Homography& H_1_from_0, const std::vector<cv::Point2f>& points0,
                                       const std::vector<cv::Point2f>& points1);

// How many of `errors` are below `threshold` (strictly).
int CountBelow(const std::vector<double>& errors, double threshold);

// log10 of the number of false alarms of `k` of `n` matches agreeing with one model within
// `threshold` px in an image of `size`, when `tests` models were tried: a match that carries no
// information lands within the threshold with probability p = pi threshold^2 / area, so
// NFA = tests * P[Binomial(n, p) >= k]. Comparable across match sets of different sizes (an
// ensemble's members); below 0 is meaningful, and the lower the stronger. 0 when k is 0.
double Log10MatchNfa(int n, int k, double threshold, const cv::Size& size, double tests = 1);

}  // namespace mapglue
