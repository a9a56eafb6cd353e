// Bridges between libtorch and the rest of mapglue: safetensors <-> tensors, strict state-dict
// loading by reference names, cv::Mat <-> tensors, devices.
#pragma once

#include <torch/torch.h>

#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "mapglue/core/safetensors.h"

namespace mapglue {

// A tensor with the same dtype, shape and values (a copy; CPU).
torch::Tensor ToTorch(const TensorData& data);
// The tensor's values (moved to CPU, made contiguous) in the matching safetensors dtype.
TensorData FromTorch(const torch::Tensor& tensor);

// Loads every parameter and buffer of `module` from the tensors named `prefix + name`, converting
// dtypes (F16 weights become the module's F32). Strict: a missing tensor, a tensor of another
// shape, or a tensor under `prefix` that the module does not have (unless it starts with one of
// `ignore`, each taken after the prefix) is an Error naming it and the file.
void LoadStateDict(torch::nn::Module& module, const SafeTensors& file, const std::string& prefix = "",
                   const std::vector<std::string>& ignore = {});

// Every parameter and buffer of `module` under `prefix + name`, as stored tensors (F32, or F16
// when `half` is set; integer buffers keep their dtype).
void SaveStateDict(const torch::nn::Module& module, SafeTensors* file, const std::string& prefix = "",
                   bool half = false);

// "cpu" or "cuda" to a torch device; "cuda" without a GPU is an Error.
torch::Device ParseDevice(const std::string& name);

// A CV_8UC3 RGB image to [1, 3, H, W] float32 in [0, 1] (u8 / 255, as the reference models do).
torch::Tensor RgbToTensor(const cv::Mat& rgb);
// [1, 3, H, W] RGB in [0, 1] to [1, 1, H, W] gray: 0.299 R + 0.587 G + 0.114 B, in float32.
torch::Tensor RgbToGray(const torch::Tensor& rgb);

// CPU autocast to bfloat16 while alive (convolutions and linear layers run in bf16); nothing when off.
class CpuAutocast {
 public:
  explicit CpuAutocast(bool on);
  ~CpuAutocast();
  CpuAutocast(const CpuAutocast&) = delete;
  CpuAutocast& operator=(const CpuAutocast&) = delete;

 private:
  bool on_;
};

// The 4-d parameters of `module` (convolution weights) in channels-last layout, which oneDNN's
// CPU convolutions run faster on; inputs follow with .contiguous(torch::MemoryFormat::ChannelsLast).
void ToChannelsLast(torch::nn::Module& module);

// [N, D] float32 tensor <-> CV_32F Mat (copies).
cv::Mat TensorToMat(const torch::Tensor& tensor);
torch::Tensor MatToTensor(const cv::Mat& mat);
// A CV_32F Mat as an [N, D] float32 CPU tensor over the Mat's own buffer, which the tensor keeps
// alive (no copy; a non-continuous Mat is copied first). The tensor is for reading: writing to it
// writes to the Mat.
torch::Tensor MatView(const cv::Mat& mat);
// Points as an [N, 2] float32 CPU tensor of (x, y) (one copy).
torch::Tensor PointsToTensor(const std::vector<cv::Point2f>& points);

}  // namespace mapglue
