// Simulated sensor modalities for training (issue 13, after MINIMA's idea of rendering one optical
// image as another modality): every optical image of the training split becomes an endless supply
// of cross-modal pairs whose ground truth is exact, because a rendering changes the intensities and
// never the geometry. CPU renderings with OpenCV, 0.2-10 ms each at 512 px. Torch-free.
#pragma once

#include <opencv2/core.hpp>
#include <random>

namespace mapglue {

// The renderings SimulateModality can draw. Each one is a pointwise map or a symmetric local filter
// of the input (or full-resolution labels of one), so its output is pixel-aligned with the input.
enum class Modality {
  kCurve,       // gray through a random smooth curve that turns back at least once (local inversions)
  kChannelMix,  // random signed weights over the three channels, stretched to [0, 1], maybe inverted
  kSpeckle,     // SAR-like: a smoothed intensity times gamma noise of 1-4 looks, amplitude or log-compressed
  kMap,         // map-like: colour clusters as flat random grays, segment boundaries drawn as dark lines
  kEdges,       // edge-only: gradient magnitude or dilated Canny edges, maybe dark on white
  kBlurred,     // one of the renderings above, then a strong Gaussian blur (a coarse sensor)
  kWebMap,      // web-map style: flat pale fills for water, vegetation, buildings and bare ground,
                // bright roads with dark casings, building outlines, labels and pins as clutter
};
constexpr int kModalityCount = 7;
const char* ModalityName(Modality kind);  // "curve", "channel_mix", ...

// `image`: CV_8UC3 (LoadImage's RGB order; the channel mix does not care about the order) or
// CV_8UC1. Returns a CV_32FC1 image in [0, 1] of the input's size, pixel-aligned with it. Every
// random choice is drawn from `rng`, so the output is a pure function of (image, rng state). Throws
// Error on an empty image or another type.
cv::Mat SimulateModality(const cv::Mat& image, Modality kind, std::mt19937_64& rng);
// The kind drawn uniformly from the seven.
cv::Mat SimulateModality(const cv::Mat& image, std::mt19937_64& rng);

}  // namespace mapglue
