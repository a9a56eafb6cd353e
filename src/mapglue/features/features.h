// Keypoints with descriptors, and the extractor interface every method implements.
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "mapglue/io/image.h"

namespace mapglue {

struct Features {
  std::vector<cv::Point2f> keypoints;  // [N], pixels of the image the extractor saw
  std::vector<float> scores;           // [N], detector response (higher is better)
  cv::Mat descriptors;                 // [N, D]: CV_32F (real) or CV_8U (binary, Hamming)
  cv::Mat semantic;                    // [N, 256] CV_32F semantic descriptors, or empty
  cv::Size image_size;                 // size of the image the keypoints live in
  // The dense descriptor map of a SuperPoint-type extractor (else empty): one L2-normalised row
  // per 8 x 8 cell, [cells.height * cells.width, D] CV_32F row-major over the cells, of the image
  // scaled by dense_scale (network pixels per image pixel, x and y). Read by RefineMatchPoints.
  cv::Mat dense;
  cv::Size cells;
  cv::Point2d dense_scale{1, 1};
  // The fine feature map of a model with a fine matching head (FineNet, features/superpoint.h;
  // else empty): [C, fine_size.height * fine_size.width] CV_32F, channel-major, over the network's
  // input (scaled by dense_scale). Read by RefineMatchesFine (features/fine_refine.h).
  cv::Mat fine;
  cv::Size fine_size;
  double fine_temperature = 0.1;  // of the head's window softmax (ModelConfig::fine_temperature)

  size_t size() const { return keypoints.size(); }
  bool binary() const { return descriptors.type() == CV_8U; }
};

// Detects keypoints and describes them. Implementations: OpenCV SIFT/ORB/AKAZE (classical.h), SES
// and SuperPoint (superpoint_extractor.h). Every implementation keeps its keypoints to the pixels
// with signal (features/signal_mask.h): data, not flat, away from the image's and nodata's edges.
// Extract() may be called from one thread at a time per instance.
class Extractor {
 public:
  virtual ~Extractor() = default;
  virtual std::string Name() const = 0;
  virtual Features Extract(const Image& image) = 0;
};

}  // namespace mapglue
