// Reading the structure fields of align/structure.h under a homography: projecting image0's
// pixels into image1, sampling image1's field there, and turning the sample into image0's frame.
// Shared by the refinement and the scores (not installed API).
#pragma once

#include <cmath>
#include <opencv2/core.hpp>

#include "mapglue/geometry/homography.h"

namespace mapglue::field {

// Maps p by h; false when p lands at or beyond the horizon (w <= 0 for a normalised h).
inline bool ProjectFront(const Homography& h, double x, double y, double* u, double* v) {
  const double w = h(2, 0) * x + h(2, 1) * y + h(2, 2);
  if (!(w > 1e-9)) return false;
  *u = (h(0, 0) * x + h(0, 1) * y + h(0, 2)) / w;
  *v = (h(1, 0) * x + h(1, 1) * y + h(1, 2)) / w;
  return std::isfinite(*u) && std::isfinite(*v);
}

// How a structure vector of image1 at H x is read in image0's frame. The fields are doubled-angle
// gradient orientations (align/structure.h): where H turns the ground by phi, image1's vectors are
// turned by 2 phi, so comparing them unturned refuses a right H about 45-135 deg away from upright
// (at 90 deg every vector flips sign). phi is the rotation of H's local Jacobian J at x (the
// rotation of J's polar decomposition, which J^-T, the map of gradients, shares); a J with a
// negative determinant (a mirrored pair) also reflects the orientation.
struct Turn {
  float c = 1, s = 0;  // cos 2 phi, sin 2 phi
  bool flip = false;
  cv::Vec2f operator()(const cv::Vec2f& b) const {
    const cv::Vec2f r(c * b[0] + s * b[1], -s * b[0] + c * b[1]);
    return flip ? cv::Vec2f(r[0], -r[1]) : r;
  }
};

// The Turn of h at the image0 pixel that it maps to (u, v) in front of the camera (denominator
// w > 0, as ProjectFront requires): J * w = [h00 - u h20, h01 - u h21; h10 - v h20, h11 - v h21].
inline Turn TurnAt(const Homography& h, double u, double v) {
  const double j00 = h(0, 0) - u * h(2, 0), j01 = h(0, 1) - u * h(2, 1);
  const double j10 = h(1, 0) - v * h(2, 0), j11 = h(1, 1) - v * h(2, 1);
  Turn t;
  t.flip = j00 * j11 - j01 * j10 < 0;
  // Rotation part: J = R(phi) S (S symmetric), or J = R(phi) diag(1, -1) S when mirrored.
  const double a = t.flip ? j00 - j11 : j00 + j11, b = t.flip ? j10 + j01 : j10 - j01;
  const double r = a * a + b * b;
  if (r > 0) {
    t.c = static_cast<float>((a * a - b * b) / r);
    t.s = static_cast<float>(2 * a * b / r);
  }
  return t;
}

inline bool Inside(double u, double v, const cv::Size& size, double guard) {
  return u >= guard && v >= guard && u <= size.width - 1 - guard && v <= size.height - 1 - guard;
}

// Bilinear sample of a CV_32FC2 field; needs 0 <= u <= cols - 2 and 0 <= v <= rows - 2.
inline cv::Vec2f Sample(const cv::Mat& f, double u, double v) {
  const int x = static_cast<int>(u), y = static_cast<int>(v);
  const float ax = static_cast<float>(u - x), ay = static_cast<float>(v - y);
  const cv::Vec2f* r0 = f.ptr<cv::Vec2f>(y) + x;
  const cv::Vec2f* r1 = f.ptr<cv::Vec2f>(y + 1) + x;
  const cv::Vec2f top = r0[0] + (r0[1] - r0[0]) * ax, bottom = r1[0] + (r1[1] - r1[0]) * ax;
  return top + (bottom - top) * ay;
}

}  // namespace mapglue::field
