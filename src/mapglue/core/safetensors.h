// The safetensors container: an 8-byte little-endian header length N, N bytes of JSON
// ({name: {dtype, shape, data_offsets}}, plus an optional "__metadata__" of strings), then the
// raw little-endian tensor bytes. Torch-free: tensors are typed byte buffers.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace mapglue {

enum class DType { F64, F32, F16, BF16, I64, I32, I16, I8, U8, BOOL };

const char* DTypeName(DType dtype);   // "F32", ...
size_t DTypeSize(DType dtype);        // bytes per element

struct TensorData {
  DType dtype = DType::F32;
  std::vector<int64_t> shape;   // [] is a scalar (one element)
  std::vector<uint8_t> bytes;   // numel() * DTypeSize(dtype) bytes, little-endian

  int64_t numel() const;
  // The values converted to float (from F64/F32/F16/BF16/integers/bool).
  std::vector<float> ToFloat() const;
  static TensorData FromFloat(const std::vector<float>& values, std::vector<int64_t> shape);
  // Stores values as IEEE half precision (round to nearest even).
  static TensorData FromFloatAsF16(const std::vector<float>& values, std::vector<int64_t> shape);
  static TensorData FromInt64(const std::vector<int64_t>& values, std::vector<int64_t> shape);
  static TensorData FromU8(const std::vector<uint8_t>& values, std::vector<int64_t> shape);
};

struct SafeTensors {
  std::map<std::string, TensorData> tensors;
  std::map<std::string, std::string> metadata;

  // Throws Error naming `name` and the file when the tensor is absent.
  const TensorData& at(const std::string& name) const;
  bool contains(const std::string& name) const { return tensors.count(name) > 0; }
  // Whether any tensor's name starts with `prefix` (e.g. "matcher.").
  bool contains_prefix(const std::string& prefix) const {
    const auto it = tensors.lower_bound(prefix);
    return it != tensors.end() && it->first.compare(0, prefix.size(), prefix) == 0;
  }
  std::string source;  // file it was read from, for messages
};

// Reads a file. Throws Error naming the file on a missing file, a truncated or malformed header,
// an unknown dtype, offsets outside the data or inconsistent with shape and dtype.
SafeTensors ReadSafetensors(const std::string& path);
// Parses an in-memory buffer; `name` is used in error messages.
SafeTensors ParseSafetensors(const std::vector<char>& buffer, const std::string& name);

// Writes atomically (temporary file, then rename). Tensors are laid out contiguously, the header
// padded with spaces so data starts 8-byte aligned.
void WriteSafetensors(const std::string& path, const SafeTensors& file);

// The element-wise mean of `files` (weight averaging along a training run, as in stochastic weight
// averaging): every file must hold the same tensor names, dtypes and shapes. F32 and F16 tensors
// are averaged in double and stored back in their dtype; tensors of any other dtype must be equal
// in every file. Metadata is the first file's. Throws Error naming the files on a mismatch.
SafeTensors AverageSafetensors(const std::vector<SafeTensors>& files);

// IEEE half <-> float conversions (exact for half -> float).
float HalfToFloat(uint16_t h);
uint16_t FloatToHalf(float f);

}  // namespace mapglue
