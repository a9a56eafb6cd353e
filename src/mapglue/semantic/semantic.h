// MapGlue's semantic branch (paper section IV.B): MobileSAM's image encoder gives a dense
// 256 x 64 x 64 embedding per image; d_sem is sampled from it at the keypoints. Torch-free header.
//
// Keypoint coordinates. MobileSAM resizes the image (W x H) to (W', H') = SamResizeShape, longest
// side 1024, with Pillow's half-pixel bilinear filter, and pads it at the bottom/right to 1024 x 1024.
// The embedding has stride 16 on that canvas: cell (i, j) covers canvas pixels [16j, 16j + 16) x
// [16i, 16i + 16), centred at 16j + 7.5. With pixel centres at integers and per-axis scales
// s_x = W' / W, s_y = H' / H, an image pixel (x, y) lies at
//   x_embed = (x + 0.5) * s_x / 16 - 0.5,   y_embed = (y + 0.5) * s_y / 16 - 0.5
// in cell units; sampling is bilinear there (grid_sample, align_corners = false, border padding),
// then L2-normalised.
#pragma once

#include <memory>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "mapglue/core/safetensors.h"
#include "mapglue/features/features.h"
#include "mapglue/io/image.h"

namespace mapglue {

struct SemanticOptions {
  // safetensors with MobileSAM's image encoder (`image_encoder.*` of mobile_sam.pt; see the README,
  // "Semantic descriptors (MobileSAM)"). Required: there is no fallback to random weights.
  std::string weights;
  std::string prefix = "image_encoder.";  // prefix of the tensor names in that file
  std::string device = "cpu";
  // Throws Error when no weights file is given or the file does not exist (naming it).
  void Check() const;
};

// The dense embedding of one image. Compute it once per image and sample it for any keypoints
// (an image matched against several others is encoded once).
struct SemanticEmbedding {
  TensorData dense;                 // [256, 64, 64] float32 over the padded 1024 x 1024 canvas
  cv::Size image_size;              // the image it was computed from
  double scale_x = 0, scale_y = 0;  // canvas pixels per image pixel (W' / W, H' / H)
  bool empty() const { return dense.bytes.empty(); }
};

// Embedding coordinates (cell units, cell centres at integers) of an image pixel; see the top.
cv::Point2d SemanticGridPoint(const SemanticEmbedding& embedding, const cv::Point2f& pixel);

// d_sem: [N, 256] CV_32F, bilinearly sampled at `keypoints` (pixels of the embedded image) and
// L2-normalised per row. Throws Error when the embedding is empty or not [C, h, w].
cv::Mat SampleSemantic(const SemanticEmbedding& embedding, const std::vector<cv::Point2f>& keypoints);

class SemanticEncoder {
 public:
  // Loads the weights strictly (unused classifier head `head.*` / `norm_head.*` ignored); throws
  // Error naming the file, and the tensor on a missing, unexpected or mis-shaped one.
  explicit SemanticEncoder(const SemanticOptions& options);
  ~SemanticEncoder();
  SemanticEncoder(const SemanticEncoder&) = delete;
  SemanticEncoder& operator=(const SemanticEncoder&) = delete;

  const std::string& weights() const;  // the file the encoder was loaded from
  // The embedding of `image` (RGB, any size; resized and padded as MobileSAM).
  SemanticEmbedding Embed(const Image& image);
  // Embeds `image` and fills features->semantic at its keypoints; returns the embedding for reuse.
  SemanticEmbedding Describe(const Image& image, Features* features);
  double last_seconds() const;  // wall time of the last Embed (preprocessing + network)

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace mapglue
