// Homography helpers. A homography is named by what it maps: H_1_from_0 maps image0 pixels to
// image1 pixels. Pixels are 0-based with the origin at the centre of the top-left pixel.
#pragma once

#include <opencv2/core.hpp>
#include <vector>

namespace mapglue {

using Homography = cv::Matx33d;

// H_c_from_a = H_c_from_b * H_b_from_a.
inline Homography Compose(const Homography& c_from_b, const Homography& b_from_a) { return c_from_b * b_from_a; }

// Inverse normalised so that H(2,2) = 1 where possible.
Homography Invert(const Homography& h);

// Scales so that H(2,2) = 1 (unchanged when H(2,2) is ~0).
Homography Normalize(const Homography& h);

Homography Translation(double tx, double ty);

// The pixel transform of resizing an image by factors (sx, sy) with OpenCV's pixel-centre
// convention: x' = sx (x + 0.5) - 0.5. This is exactly what cv::resize does.
Homography ResizeTransform(double sx, double sy);

// The resize transform from an image of size `from` to one of size `to`.
Homography ResizeTransform(const cv::Size& from, const cv::Size& to);

// H expressed for resized images: S1 * H * S0^-1.
Homography Rescale(const Homography& h_1_from_0, const Homography& s0, const Homography& s1);

// Converts a homography between coordinates whose pixel centres sit at `origin_offset` + index
// into 0-based ones: T^-1 H T with T = translate(offset, offset). Offset 1 is MATLAB's 1-based
// convention, 0.5 the pixel-corner convention (origin at the top-left corner of the image).
Homography ShiftOrigin(const Homography& h, double origin_offset);
inline Homography FromOneBased(const Homography& h) { return ShiftOrigin(h, 1.0); }
inline Homography FromPixelCorners(const Homography& h) { return ShiftOrigin(h, 0.5); }

// Maps points; a point mapped to infinity (w ~ 0) becomes (inf, inf).
cv::Point2d Project(const Homography& h, const cv::Point2d& p);
std::vector<cv::Point2d> Project(const Homography& h, const std::vector<cv::Point2d>& points);

// The four corners of an image, pixel centres: (0,0), (w-1,0), (w-1,h-1), (0,h-1).
std::vector<cv::Point2d> Corners(const cv::Size& size);

// True when all entries are finite and the matrix is well conditioned enough to invert.
bool IsFinite(const Homography& h);

}  // namespace mapglue
