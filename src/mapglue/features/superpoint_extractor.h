// SuperPoint and SES (Saliency-Enhanced SuperPoint, paper section IV.A) as an Extractor.
// Torch-free header: the network lives behind a pointer.
#pragma once

#include <memory>
#include <string>

#include "mapglue/core/safetensors.h"
#include "mapglue/features/features.h"
#include "mapglue/features/keypoint_config.h"

namespace mapglue {

struct SuperPointOptions {
  KeypointConfig keypoints;       // the model's selection parameters (SES or NMS, thresholds)
  std::string weights;            // safetensors with conv1a.weight ... convDb.bias
  std::string prefix;             // prefix of the tensor names in that file ("" for a converted checkpoint)
  // Prefix of the fine matching head's tensors in that file (FineNet, features/superpoint.h;
  // "fine." in a model file), "" for none. With it, Extract also gives Features::fine.
  std::string fine_prefix;
  bool fine_centred = false;  // FineNetImpl::centred
  double fine_temperature = 0.1;  // Features::fine_temperature (ModelConfig's)
  int max_keypoints = 2048;       // top K by score (fewer when there are fewer candidates)
  int max_side = 0;               // network input longer side (0 = the image as given)
  std::string device = "cpu";
  // The CNN's arithmetic: fp32, bf16 (convolutions under CPU autocast, channels-last), or auto
  // (bf16 on CPUs with AMX or AVX512-BF16). Selection and outputs stay fp32.
  std::string precision = "fp32";
  void Check() const;
};

// The dense outputs of one image, at the network's input resolution.
struct DenseMaps {
  TensorData scores;       // [H8, W8] float32, H8 = 8 * floor(H / 8)
  TensorData descriptors;  // [256, H / 8, W / 8] float32, L2-normalised
  TensorData saliency;     // [H8, W8] float32, G_norm of Eq. 1 (SES only)
  double scale_x = 1, scale_y = 1;  // network pixels per image pixel
};

class SuperPointExtractor : public Extractor {
 public:
  // Loads options.weights strictly; throws Error naming the file and tensor on any mismatch.
  explicit SuperPointExtractor(const SuperPointOptions& options);
  // Takes the weights from `file` under options.prefix (options.weights is ignored).
  SuperPointExtractor(const SuperPointOptions& options, const SafeTensors& file);
  ~SuperPointExtractor() override;

  std::string Name() const override;
  // Keypoints in the pixels of `image`, descriptors [N, 256] CV_32F.
  Features Extract(const Image& image) override;
  // The same, and the dense maps when `dense` is non-null.
  Features Extract(const Image& image, DenseMaps* dense);

  // Seconds spent in the last call: CNN, saliency map, NMS + selection + sampling.
  struct Times {
    double cnn = 0, saliency = 0, select = 0;
  };
  const Times& last_times() const { return times_; }

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
  Times times_;
};

}  // namespace mapglue
