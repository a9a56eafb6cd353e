#include <torch/torch.h>

#include "mapglue/core/torch_util.h"

#include <ATen/autocast_mode.h>

#include <cstring>
#include <set>

#include "mapglue/core/error.h"

namespace mapglue {

namespace {

torch::ScalarType ScalarTypeOf(DType dtype) {
  switch (dtype) {
    case DType::F64: return torch::kFloat64;
    case DType::F32: return torch::kFloat32;
    case DType::F16: return torch::kFloat16;
    case DType::BF16: return torch::kBFloat16;
    case DType::I64: return torch::kInt64;
    case DType::I32: return torch::kInt32;
    case DType::I16: return torch::kInt16;
    case DType::I8: return torch::kInt8;
    case DType::U8: return torch::kUInt8;
    case DType::BOOL: return torch::kBool;
  }
  Fail("unsupported dtype");
}

DType DTypeOf(torch::ScalarType type) {
  switch (type) {
    case torch::kFloat64: return DType::F64;
    case torch::kFloat32: return DType::F32;
    case torch::kFloat16: return DType::F16;
    case torch::kBFloat16: return DType::BF16;
    case torch::kInt64: return DType::I64;
    case torch::kInt32: return DType::I32;
    case torch::kInt16: return DType::I16;
    case torch::kInt8: return DType::I8;
    case torch::kUInt8: return DType::U8;
    case torch::kBool: return DType::BOOL;
    default: Fail("tensor dtype ", c10::toString(type), " cannot be stored in safetensors");
  }
}

std::string ShapeString(c10::IntArrayRef shape) {
  std::string s = "[";
  for (size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  return s + "]";
}

}  // namespace

torch::Tensor ToTorch(const TensorData& data) {
  torch::Tensor t = torch::empty(data.shape, torch::TensorOptions().dtype(ScalarTypeOf(data.dtype)));
  Require(static_cast<size_t>(t.nbytes()) == data.bytes.size(), "tensor byte size does not match its shape");
  if (!data.bytes.empty()) std::memcpy(t.data_ptr(), data.bytes.data(), data.bytes.size());
  return t;
}

TensorData FromTorch(const torch::Tensor& tensor) {
  const torch::Tensor t = tensor.detach().to(torch::kCPU).contiguous();
  TensorData data;
  data.dtype = DTypeOf(t.scalar_type());
  data.shape.assign(t.sizes().begin(), t.sizes().end());
  data.bytes.resize(t.nbytes());
  if (t.nbytes() > 0) std::memcpy(data.bytes.data(), t.data_ptr(), t.nbytes());
  return data;
}

void LoadStateDict(torch::nn::Module& module, const SafeTensors& file, const std::string& prefix,
                   const std::vector<std::string>& ignore) {
  torch::NoGradGuard no_grad;
  std::set<std::string> used;
  auto load = [&](const std::string& name, torch::Tensor& target) {
    const std::string key = prefix + name;
    Require(file.contains(key), file.source, ": missing tensor '", key, "' (expected ", ShapeString(target.sizes()),
            ")");
    const torch::Tensor source = ToTorch(file.at(key));
    Require(source.sizes() == target.sizes(), file.source, ": tensor '", key, "' has shape ",
            ShapeString(source.sizes()), ", the model expects ", ShapeString(target.sizes()));
    if (source.is_floating_point())
      Require(torch::isfinite(source).all().item<bool>(), file.source, ": tensor '", key,
              "' holds NaN or infinite values (a corrupt or diverged model)");
    target.copy_(source.to(target.scalar_type()));
    used.insert(key);
  };
  for (auto& p : module.named_parameters(/*recurse=*/true)) load(p.key(), p.value());
  for (auto& b : module.named_buffers(/*recurse=*/true)) load(b.key(), b.value());
  for (const auto& [key, tensor] : file.tensors) {
    if (key.compare(0, prefix.size(), prefix) != 0 || used.count(key)) continue;
    bool ignored = false;
    for (const auto& skip : ignore) ignored |= key.compare(prefix.size(), skip.size(), skip) == 0;
    Require(ignored, file.source, ": unexpected tensor '", key, "' (the model has no such parameter)");
  }
}

void SaveStateDict(const torch::nn::Module& module, SafeTensors* file, const std::string& prefix, bool half) {
  auto store = [&](const std::string& name, const torch::Tensor& t) {
    torch::Tensor v = t.detach();
    if (v.is_floating_point()) v = v.to(half ? torch::kFloat16 : torch::kFloat32);
    file->tensors[prefix + name] = FromTorch(v);
  };
  for (const auto& p : module.named_parameters(true)) store(p.key(), p.value());
  for (const auto& b : module.named_buffers(true)) store(b.key(), b.value());
}

torch::Device ParseDevice(const std::string& name) {
  if (name == "cpu") return torch::kCPU;
  if (name == "cuda") {
    Require(torch::cuda::is_available(), "device cuda: no CUDA device is available (this libtorch ",
            torch::cuda::is_available() ? "has" : "may lack", " CUDA support)");
    return torch::kCUDA;
  }
  Fail("unknown device '", name, "' (expected cpu or cuda)");
}

torch::Tensor RgbToTensor(const cv::Mat& rgb) {
  Require(rgb.type() == CV_8UC3, "RgbToTensor: expected an 8-bit RGB image");
  const cv::Mat c = rgb.isContinuous() ? rgb : rgb.clone();
  torch::Tensor t = torch::from_blob(const_cast<uchar*>(c.ptr<uchar>()), {c.rows, c.cols, 3}, torch::kUInt8);
  return (t.permute({2, 0, 1}).to(torch::kFloat32) / 255.0f).unsqueeze(0).contiguous();
}

torch::Tensor RgbToGray(const torch::Tensor& rgb) {
  using torch::indexing::Slice;
  const torch::Tensor r = rgb.index({Slice(), Slice(0, 1)}), g = rgb.index({Slice(), Slice(1, 2)}),
                      b = rgb.index({Slice(), Slice(2, 3)});
  return r * 0.299f + g * 0.587f + b * 0.114f;
}

cv::Mat TensorToMat(const torch::Tensor& tensor) {
  const torch::Tensor t = tensor.detach().to(torch::kCPU, torch::kFloat32).contiguous();
  Require(t.dim() == 2, "TensorToMat: expected a 2-d tensor");
  cv::Mat m(static_cast<int>(t.size(0)), static_cast<int>(t.size(1)), CV_32F);
  if (t.numel() > 0) std::memcpy(m.data, t.data_ptr<float>(), t.numel() * sizeof(float));
  return m;
}

torch::Tensor MatToTensor(const cv::Mat& mat) {
  Require(mat.type() == CV_32F, "MatToTensor: expected a CV_32F matrix");
  const cv::Mat c = mat.isContinuous() ? mat : mat.clone();
  return torch::from_blob(const_cast<float*>(c.ptr<float>()), {c.rows, c.cols}, torch::kFloat32).clone();
}

torch::Tensor MatView(const cv::Mat& mat) {
  Require(mat.type() == CV_32F, "MatView: expected a CV_32F matrix");
  const cv::Mat c = mat.isContinuous() ? mat : mat.clone();
  // The deleter holds a reference to the Mat's buffer until the tensor's storage is freed.
  return torch::from_blob(
      const_cast<float*>(c.ptr<float>()), {c.rows, c.cols}, [keep = c](void*) mutable { keep.release(); },
      torch::kFloat32);
}

torch::Tensor PointsToTensor(const std::vector<cv::Point2f>& points) {
  static_assert(sizeof(cv::Point2f) == 2 * sizeof(float), "cv::Point2f is two packed floats");
  torch::Tensor t = torch::empty({static_cast<int64_t>(points.size()), 2}, torch::kFloat32);
  if (!points.empty()) std::memcpy(t.data_ptr<float>(), points.data(), points.size() * sizeof(cv::Point2f));
  return t;
}

CpuAutocast::CpuAutocast(bool on) : on_(on) {
  if (!on_) return;
  at::autocast::set_autocast_cpu_dtype(at::kBFloat16);
  at::autocast::set_cpu_enabled(true);
}

CpuAutocast::~CpuAutocast() {
  if (!on_) return;
  at::autocast::set_cpu_enabled(false);
  at::autocast::clear_cache();
}

void ToChannelsLast(torch::nn::Module& module) {
  torch::NoGradGuard no_grad;
  for (auto& p : module.parameters())
    if (p.dim() == 4) p.set_data(p.contiguous(torch::MemoryFormat::ChannelsLast));
}

}  // namespace mapglue
