#include "mapglue/core/safetensors.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <nlohmann/json.hpp>

#include "mapglue/core/error.h"
#include "mapglue/core/files.h"

namespace mapglue {
namespace {

constexpr uint64_t kMaxHeaderBytes = 100ull * 1024 * 1024;

struct DTypeInfo {
  DType dtype;
  const char* name;
  size_t size;
};

constexpr DTypeInfo kDTypes[] = {
    {DType::F64, "F64", 8}, {DType::F32, "F32", 4},   {DType::F16, "F16", 2}, {DType::BF16, "BF16", 2},
    {DType::I64, "I64", 8}, {DType::I32, "I32", 4},   {DType::I16, "I16", 2}, {DType::I8, "I8", 1},
    {DType::U8, "U8", 1},   {DType::BOOL, "BOOL", 1},
};

const DTypeInfo& Info(DType dtype) {
  for (const DTypeInfo& info : kDTypes) {
    if (info.dtype == dtype) return info;
  }
  Fail("unknown DType value ", static_cast<int>(dtype));
}

bool ParseDType(const std::string& name, DType* dtype) {
  for (const DTypeInfo& info : kDTypes) {
    if (name == info.name) {
      *dtype = info.dtype;
      return true;
    }
  }
  return false;
}

// Product of the dims; false on a negative dim or an overflow past 2^62.
bool CheckedNumel(const std::vector<int64_t>& shape, int64_t* numel) {
  int64_t n = 1;
  for (int64_t d : shape) {
    if (d < 0) return false;
    if (d != 0 && n > (int64_t{1} << 62) / d) return false;
    n *= d;
  }
  *numel = n;
  return true;
}

std::string ShapeString(const std::vector<int64_t>& shape) {
  std::string s = "[";
  for (size_t i = 0; i < shape.size(); ++i) s += (i ? "," : "") + std::to_string(shape[i]);
  return s + "]";
}

// Little-endian loads and stores, independent of the host byte order.
template <typename U>
U LoadLE(const uint8_t* p) {
  U v = 0;
  for (size_t i = 0; i < sizeof(U); ++i) v |= static_cast<U>(static_cast<U>(p[i]) << (8 * i));
  return v;
}

template <typename U>
void StoreLE(U v, uint8_t* p) {
  for (size_t i = 0; i < sizeof(U); ++i) p[i] = static_cast<uint8_t>(v >> (8 * i));
}

// The bits of `from` read as a T of the same size (float <-> uint32_t, double <-> uint64_t).
template <typename T, typename U>
T BitsTo(U from) {
  static_assert(sizeof(T) == sizeof(U));
  T v;
  std::memcpy(&v, &from, sizeof(T));
  return v;
}

int64_t NumelOrFail(const std::vector<int64_t>& shape, const char* what) {
  int64_t n = 0;
  Require(CheckedNumel(shape, &n), what, ": invalid shape ", ShapeString(shape));
  return n;
}

}  // namespace

const char* DTypeName(DType dtype) { return Info(dtype).name; }
size_t DTypeSize(DType dtype) { return Info(dtype).size; }

int64_t TensorData::numel() const { return NumelOrFail(shape, "TensorData"); }

std::vector<float> TensorData::ToFloat() const {
  const int64_t n = numel();
  const size_t es = DTypeSize(dtype);
  Require(bytes.size() == static_cast<size_t>(n) * es, "TensorData::ToFloat: ", bytes.size(),
          " bytes do not match ", DTypeName(dtype), " ", ShapeString(shape));
  std::vector<float> out(static_cast<size_t>(n));
  const uint8_t* p = bytes.data();
  for (size_t i = 0; i < out.size(); ++i, p += es) {
    switch (dtype) {
      case DType::F64: out[i] = static_cast<float>(BitsTo<double>(LoadLE<uint64_t>(p))); break;
      case DType::F32: out[i] = BitsTo<float>(LoadLE<uint32_t>(p)); break;
      case DType::F16: out[i] = HalfToFloat(LoadLE<uint16_t>(p)); break;
      case DType::BF16: out[i] = BitsTo<float>(static_cast<uint32_t>(LoadLE<uint16_t>(p)) << 16); break;
      case DType::I64: out[i] = static_cast<float>(static_cast<int64_t>(LoadLE<uint64_t>(p))); break;
      case DType::I32: out[i] = static_cast<float>(static_cast<int32_t>(LoadLE<uint32_t>(p))); break;
      case DType::I16: out[i] = static_cast<float>(static_cast<int16_t>(LoadLE<uint16_t>(p))); break;
      case DType::I8: out[i] = static_cast<float>(static_cast<int8_t>(*p)); break;
      case DType::U8: out[i] = static_cast<float>(*p); break;
      case DType::BOOL: out[i] = *p ? 1.0f : 0.0f; break;
    }
  }
  return out;
}

namespace {
// A tensor of `dtype` holding `values`, each written by store(value, destination).
template <typename T, typename Store>
TensorData Pack(const char* who, DType dtype, const std::vector<T>& values, std::vector<int64_t> shape, Store store) {
  const int64_t n = NumelOrFail(shape, who);
  Require(static_cast<int64_t>(values.size()) == n, who, ": ", values.size(), " values do not fill shape ",
          ShapeString(shape));
  TensorData t;
  t.dtype = dtype;
  t.shape = std::move(shape);
  const size_t size = DTypeSize(dtype);
  t.bytes.resize(values.size() * size);
  for (size_t i = 0; i < values.size(); ++i) store(values[i], &t.bytes[size * i]);
  return t;
}
}  // namespace

TensorData TensorData::FromFloat(const std::vector<float>& values, std::vector<int64_t> shape) {
  return Pack("TensorData::FromFloat", DType::F32, values, std::move(shape),
              [](float v, uint8_t* p) { StoreLE(BitsTo<uint32_t>(v), p); });
}

TensorData TensorData::FromFloatAsF16(const std::vector<float>& values, std::vector<int64_t> shape) {
  return Pack("TensorData::FromFloatAsF16", DType::F16, values, std::move(shape),
              [](float v, uint8_t* p) { StoreLE(FloatToHalf(v), p); });
}

TensorData TensorData::FromInt64(const std::vector<int64_t>& values, std::vector<int64_t> shape) {
  return Pack("TensorData::FromInt64", DType::I64, values, std::move(shape),
              [](int64_t v, uint8_t* p) { StoreLE(static_cast<uint64_t>(v), p); });
}

TensorData TensorData::FromU8(const std::vector<uint8_t>& values, std::vector<int64_t> shape) {
  return Pack("TensorData::FromU8", DType::U8, values, std::move(shape), [](uint8_t v, uint8_t* p) { *p = v; });
}

const TensorData& SafeTensors::at(const std::string& name) const {
  auto it = tensors.find(name);
  if (it == tensors.end()) Fail(source.empty() ? "safetensors" : source, ": tensor '", name, "' is missing");
  return it->second;
}

SafeTensors ParseSafetensors(const std::vector<char>& buffer, const std::string& name) {
  const uint64_t size = buffer.size();
  Require(size >= 8, name, ": too short for a safetensors file (", size, " bytes, need at least 8)");
  const uint64_t header_len = LoadLE<uint64_t>(reinterpret_cast<const uint8_t*>(buffer.data()));
  Require(header_len < kMaxHeaderBytes, name, ": header length ", header_len,
          " is implausible (limit 100 MB); not a safetensors file?");
  Require(header_len <= size - 8, name, ": header is truncated (file has ", size, " bytes, header says ",
          header_len, ")");
  const char* header_begin = buffer.data() + 8;
  nlohmann::json header = nlohmann::json::parse(header_begin, header_begin + header_len, nullptr, false);
  Require(!header.is_discarded(), name, ": header is not valid JSON");
  Require(header.is_object(), name, ": header is not a JSON object");

  const uint64_t data_size = size - 8 - header_len;
  const uint8_t* data = reinterpret_cast<const uint8_t*>(header_begin + header_len);
  SafeTensors result;
  result.source = name;
  std::vector<std::pair<uint64_t, uint64_t>> ranges;
  for (auto it = header.begin(); it != header.end(); ++it) {
    const std::string& key = it.key();
    const nlohmann::json& entry = it.value();
    if (key == "__metadata__") {
      Require(entry.is_object(), name, ": __metadata__ is not a JSON object");
      for (auto m = entry.begin(); m != entry.end(); ++m) {
        Require(m.value().is_string(), name, ": __metadata__ entry '", m.key(), "' is not a string");
        result.metadata[m.key()] = m.value().get<std::string>();
      }
      continue;
    }
    const std::string where = name + ": tensor '" + key + "'";
    Require(entry.is_object(), where, ": entry is not a JSON object");
    Require(entry.contains("dtype") && entry["dtype"].is_string(), where, ": missing or non-string dtype");
    TensorData tensor;
    const std::string dtype_name = entry["dtype"].get<std::string>();
    Require(ParseDType(dtype_name, &tensor.dtype), where, ": unknown dtype '", dtype_name,
            "' (known: F64 F32 F16 BF16 I64 I32 I16 I8 U8 BOOL)");
    Require(entry.contains("shape") && entry["shape"].is_array(), where, ": missing or non-array shape");
    for (const nlohmann::json& d : entry["shape"]) {
      Require(d.is_number_integer() && d.get<int64_t>() >= 0, where, ": shape ", entry["shape"].dump(),
              " is not a list of non-negative integers");
      tensor.shape.push_back(d.get<int64_t>());
    }
    int64_t numel = 0;
    Require(CheckedNumel(tensor.shape, &numel), where, ": shape ", ShapeString(tensor.shape),
            " is too large");
    Require(entry.contains("data_offsets") && entry["data_offsets"].is_array() &&
                entry["data_offsets"].size() == 2,
            where, ": data_offsets must be a list [begin, end]");
    const nlohmann::json& offsets = entry["data_offsets"];
    for (const nlohmann::json& o : offsets) {
      Require(o.is_number_unsigned(), where, ": data_offsets ", offsets.dump(),
              " are not non-negative integers");
    }
    const uint64_t begin = offsets[0].get<uint64_t>(), end = offsets[1].get<uint64_t>();
    const std::string range = "[" + std::to_string(begin) + "," + std::to_string(end) + "]";
    Require(begin <= end, where, ": data_offsets ", range, " end before they begin");
    Require(end <= data_size, where, ": data_offsets ", range, " run past the data (", data_size,
            " bytes after the header)");
    const uint64_t expected = static_cast<uint64_t>(numel) * DTypeSize(tensor.dtype);
    Require(end - begin == expected, where, ": data_offsets ", range, " do not match ", dtype_name, " ",
            ShapeString(tensor.shape), " (", expected, " bytes)");
    tensor.bytes.assign(data + begin, data + end);
    if (begin < end) ranges.emplace_back(begin, end);
    result.tensors.emplace(key, std::move(tensor));
  }
  std::sort(ranges.begin(), ranges.end());
  for (size_t i = 1; i < ranges.size(); ++i) {
    Require(ranges[i].first >= ranges[i - 1].second, name, ": tensors overlap in the data (bytes ",
            ranges[i].first, " to ", ranges[i - 1].second, ")");
  }
  return result;
}

SafeTensors ReadSafetensors(const std::string& path) { return ParseSafetensors(ReadFileBytes(path), path); }

void WriteSafetensors(const std::string& path, const SafeTensors& file) {
  std::vector<const std::pair<const std::string, TensorData>*> order;
  for (const auto& entry : file.tensors) {
    Require(entry.first != "__metadata__", path, ": '__metadata__' cannot be a tensor name");
    const TensorData& t = entry.second;
    int64_t numel = 0;
    Require(CheckedNumel(t.shape, &numel), path, ": tensor '", entry.first, "': invalid shape ",
            ShapeString(t.shape));
    Require(t.bytes.size() == static_cast<uint64_t>(numel) * DTypeSize(t.dtype), path, ": tensor '",
            entry.first, "': ", t.bytes.size(), " bytes do not match ", DTypeName(t.dtype), " ",
            ShapeString(t.shape));
    order.push_back(&entry);
  }
  // Element size descending, then name: every tensor is then aligned to its own element size.
  std::stable_sort(order.begin(), order.end(), [](const auto* a, const auto* b) {
    return DTypeSize(a->second.dtype) > DTypeSize(b->second.dtype);
  });

  nlohmann::ordered_json header = nlohmann::ordered_json::object();
  uint64_t offset = 0;
  for (const auto* entry : order) {
    const TensorData& t = entry->second;
    nlohmann::ordered_json item;
    item["dtype"] = DTypeName(t.dtype);
    item["shape"] = t.shape;
    item["data_offsets"] = {offset, offset + t.bytes.size()};
    header[entry->first] = std::move(item);
    offset += t.bytes.size();
  }
  if (!file.metadata.empty()) {
    nlohmann::ordered_json meta = nlohmann::ordered_json::object();
    for (const auto& [key, value] : file.metadata) meta[key] = value;
    header["__metadata__"] = std::move(meta);
  }
  std::string text = header.dump();
  text.append((8 - text.size() % 8) % 8, ' ');
  uint8_t length[8];
  StoreLE(static_cast<uint64_t>(text.size()), length);

  WriteAtomically(path, [&](const std::string& tmp) {
    std::ofstream out(tmp, std::ios::binary);
    Require(static_cast<bool>(out), path, ": cannot open for writing");
    out.write(reinterpret_cast<const char*>(length), 8);
    out.write(text.data(), static_cast<std::streamsize>(text.size()));
    for (const auto* entry : order) {
      const std::vector<uint8_t>& bytes = entry->second.bytes;
      out.write(reinterpret_cast<const char*>(bytes.data()), static_cast<std::streamsize>(bytes.size()));
    }
    out.close();
    Require(static_cast<bool>(out), path, ": write failed (disk full?)");
  });
}

SafeTensors AverageSafetensors(const std::vector<SafeTensors>& files) {
  Require(!files.empty(), "AverageSafetensors: no files");
  SafeTensors out = files.front();
  for (const SafeTensors& f : files)
    Require(f.tensors.size() == out.tensors.size(), f.source, ": ", f.tensors.size(), " tensors, ",
            files.front().source, ": ", out.tensors.size(), "; only files of one model can be averaged");
  for (auto& [name, mean] : out.tensors) {
    const bool floating = mean.dtype == DType::F32 || mean.dtype == DType::F16;
    std::vector<double> sum(static_cast<size_t>(mean.numel()), 0.0);
    for (const SafeTensors& f : files) {
      const auto it = f.tensors.find(name);
      Require(it != f.tensors.end(), f.source, ": no tensor '", name, "' (", files.front().source, " has it)");
      const TensorData& t = it->second;
      Require(t.dtype == mean.dtype && t.shape == mean.shape, f.source, ": tensor '", name, "' is ", DTypeName(t.dtype),
              " ", ShapeString(t.shape), ", ", files.front().source, " has ", DTypeName(mean.dtype), " ",
              ShapeString(mean.shape));
      if (!floating) {
        Require(t.bytes == mean.bytes, f.source, ": ", DTypeName(t.dtype), " tensor '", name, "' differs from ",
                files.front().source, "'s; only floating-point tensors are averaged");
        continue;
      }
      const std::vector<float> v = t.ToFloat();
      for (size_t i = 0; i < v.size(); ++i) sum[i] += v[i];
    }
    if (!floating) continue;
    std::vector<float> m(sum.size());
    for (size_t i = 0; i < m.size(); ++i) m[i] = static_cast<float>(sum[i] / static_cast<double>(files.size()));
    mean = mean.dtype == DType::F16 ? TensorData::FromFloatAsF16(m, mean.shape) : TensorData::FromFloat(m, mean.shape);
  }
  out.source.clear();
  return out;
}

float HalfToFloat(uint16_t h) {
  const uint32_t sign = static_cast<uint32_t>(h & 0x8000u) << 16;
  const uint32_t exponent = (h >> 10) & 0x1fu;
  const uint32_t mantissa = h & 0x3ffu;
  if (exponent == 0) {
    // Zero or subnormal: mantissa * 2^-24, exact in float.
    const float magnitude = std::ldexp(static_cast<float>(mantissa), -24);
    return sign ? -magnitude : magnitude;
  }
  if (exponent == 31) return BitsTo<float>(sign | 0x7f800000u | (mantissa << 13));
  return BitsTo<float>(sign | ((exponent + 112) << 23) | (mantissa << 13));
}

uint16_t FloatToHalf(float f) {
  const uint32_t bits = BitsTo<uint32_t>(f);
  const uint16_t sign = static_cast<uint16_t>((bits >> 16) & 0x8000u);
  const uint32_t abs = bits & 0x7fffffffu;
  if (abs >= 0x7f800000u) {
    if (abs == 0x7f800000u) return sign | 0x7c00u;
    // NaN: keep the top payload bits and force a quiet NaN so the result stays a NaN.
    return static_cast<uint16_t>(sign | 0x7e00u | ((abs >> 13) & 0x3ffu));
  }
  const int exponent = static_cast<int>(abs >> 23) - 127;
  if (exponent > 15) return sign | 0x7c00u;
  if (abs < 0x00800000u) return sign;  // float subnormals are far below half's range
  const uint32_t mantissa = abs & 0x7fffffu;
  if (exponent >= -14) {
    uint32_t half = (static_cast<uint32_t>(exponent + 15) << 10) | (mantissa >> 13);
    const uint32_t rest = mantissa & 0x1fffu;
    // A carry out of the mantissa correctly bumps the exponent (up to infinity).
    if (rest > 0x1000u || (rest == 0x1000u && (half & 1u))) ++half;
    return static_cast<uint16_t>(sign | half);
  }
  // Half subnormal: value / 2^-24 = (mantissa | implicit bit) * 2^(exponent + 1).
  const int shift = -(exponent + 1);
  if (shift > 24) return sign;
  const uint32_t full = mantissa | 0x800000u;
  uint32_t half = full >> shift;
  const uint32_t rest = full & ((1u << shift) - 1u);
  const uint32_t halfway = 1u << (shift - 1);
  if (rest > halfway || (rest == halfway && (half & 1u))) ++half;
  return static_cast<uint16_t>(sign | half);
}

}  // namespace mapglue
