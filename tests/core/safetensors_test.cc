#include "mapglue/core/safetensors.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>

#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "test_util.h"

namespace mapglue {
namespace {

std::vector<char> MakeFile(const std::string& header, size_t data_bytes, uint64_t declared_length = ~0ull) {
  const uint64_t n = declared_length == ~0ull ? header.size() : declared_length;
  std::vector<char> buffer(8);
  for (int i = 0; i < 8; ++i) buffer[i] = static_cast<char>((n >> (8 * i)) & 0xff);
  buffer.insert(buffer.end(), header.begin(), header.end());
  buffer.resize(buffer.size() + data_bytes, 0);
  return buffer;
}

// Expects ParseSafetensors to throw an Error whose message names the file and contains `part`.
void ExpectParseError(const std::vector<char>& buffer, const std::string& part) {
  try {
    ParseSafetensors(buffer, "model.safetensors");
    FAIL() << "no error; expected one containing '" << part << "'";
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("model.safetensors"), std::string::npos) << msg;
    EXPECT_NE(msg.find(part), std::string::npos) << msg;
  }
}

TEST(Safetensors, ParsesHandMadeBuffer) {
  const std::string header =
      R"({"b":{"dtype":"F32","shape":[2],"data_offsets":[0,8]},)"
      R"("a":{"dtype":"U8","shape":[],"data_offsets":[8,9]},)"
      R"("__metadata__":{"k":"v"}})";
  std::vector<char> buffer = MakeFile(header, 9);
  const float values[2] = {1.5f, -2.0f};
  std::memcpy(buffer.data() + 8 + header.size(), values, 8);
  buffer.back() = 7;
  const SafeTensors st = ParseSafetensors(buffer, "x.safetensors");
  ASSERT_EQ(st.tensors.size(), 2u);
  EXPECT_EQ(st.at("b").ToFloat(), (std::vector<float>{1.5f, -2.0f}));
  EXPECT_EQ(st.at("a").numel(), 1);
  EXPECT_EQ(st.at("a").ToFloat(), std::vector<float>{7.0f});
  EXPECT_EQ(st.metadata.at("k"), "v");
  EXPECT_TRUE(st.contains("a"));
  EXPECT_FALSE(st.contains("c"));
  try {
    st.at("c");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("'c'"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("x.safetensors"), std::string::npos);
  }
}

TEST(Safetensors, RejectsTruncatedFile) {
  ExpectParseError(std::vector<char>(5, 0), "too short");
  ExpectParseError(std::vector<char>(), "too short");
}

TEST(Safetensors, RejectsHeaderLongerThanFile) {
  ExpectParseError(MakeFile("{}", 2, 400), "header is truncated (file has 12 bytes, header says 400)");
  ExpectParseError(MakeFile("{}", 0, 1ull << 40), "implausible");
}

TEST(Safetensors, RejectsInvalidJson) {
  ExpectParseError(MakeFile("{\"a\": [1, 2", 0), "not valid JSON");
  ExpectParseError(MakeFile("[1, 2]", 0), "not a JSON object");
}

TEST(Safetensors, RejectsBadEntries) {
  ExpectParseError(MakeFile(R"({"t":{"dtype":"F32","shape":[4],"data_offsets":[0,16]}})", 8),
                   "run past the data");
  ExpectParseError(
      MakeFile(R"({"conv1a.weight":{"dtype":"F32","shape":[64,1,3,3],"data_offsets":[0,100]}})", 100),
      "tensor 'conv1a.weight': data_offsets [0,100] do not match F32 [64,1,3,3] (2304 bytes)");
  ExpectParseError(MakeFile(R"({"t":{"dtype":"Q8","shape":[1],"data_offsets":[0,1]}})", 1),
                   "unknown dtype 'Q8'");
  ExpectParseError(MakeFile(R"({"t":{"dtype":"U8","shape":[-1],"data_offsets":[0,1]}})", 1), "shape");
  ExpectParseError(MakeFile(R"({"t":{"dtype":"U8","shape":[1.5],"data_offsets":[0,1]}})", 1), "shape");
  ExpectParseError(MakeFile(R"({"t":{"dtype":"U8","shape":[1]}})", 1), "data_offsets");
  ExpectParseError(MakeFile(R"({"t":{"dtype":"U8","shape":[1],"data_offsets":[1,0]}})", 1), "data_offsets");
  ExpectParseError(MakeFile(R"({"t":{"dtype":"U8","shape":[1],"data_offsets":[-1,0]}})", 1), "data_offsets");
  ExpectParseError(MakeFile(R"({"t":{"shape":[1],"data_offsets":[0,1]}})", 1), "dtype");
  ExpectParseError(MakeFile(R"({"t":5})", 1), "not a JSON object");
  ExpectParseError(MakeFile(R"({"__metadata__":{"a":1}})", 0), "__metadata__");
  ExpectParseError(MakeFile(R"({"__metadata__":[1]})", 0), "__metadata__");
  ExpectParseError(MakeFile(R"({"a":{"dtype":"U8","shape":[2],"data_offsets":[0,2]},)"
                            R"("b":{"dtype":"U8","shape":[2],"data_offsets":[1,3]}})",
                            3),
                   "overlap");
}

TEST(Safetensors, ReadErrorsNameTheFile) {
  const std::string dir = test::TempDir("safetensors-errors");
  try {
    ReadSafetensors(dir + "/missing.safetensors");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("missing.safetensors"), std::string::npos);
  }
  const std::string path = dir + "/short.safetensors";
  WriteTextAtomically(path, "abc");
  try {
    ReadSafetensors(path);
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
  }
}

TEST(Safetensors, WriteReadRoundTripAndLayout) {
  const std::string dir = test::TempDir("safetensors-roundtrip");
  SafeTensors st;
  st.tensors["z.f32"] = TensorData::FromFloat({1, 2, 3}, {3});
  st.tensors["a.u8"] = TensorData::FromU8({1, 2, 3, 4, 5}, {5});
  st.tensors["m.i64"] = TensorData::FromInt64({-7}, {});
  st.tensors["h.f16"] = TensorData::FromFloatAsF16({0.5f, -1.0f}, {1, 2});
  st.tensors["e.empty"] = TensorData::FromFloat({}, {0, 4});
  st.metadata["format"] = "pt";
  const std::string path = dir + "/out.safetensors";
  WriteSafetensors(path, st);
  EXPECT_EQ(std::distance(std::filesystem::directory_iterator(dir), {}), 1) << "temporary file left behind";

  const std::vector<char> bytes = ReadFileBytes(path);
  uint64_t n = 0;
  for (int i = 0; i < 8; ++i) n |= static_cast<uint64_t>(static_cast<uint8_t>(bytes[i])) << (8 * i);
  EXPECT_EQ((8 + n) % 8, 0u);
  const std::string header(bytes.data() + 8, n);
  // Element size descending, then name: I64 (8), then F32 (4: e.empty, z.f32), F16, U8.
  EXPECT_LT(header.find("m.i64"), header.find("e.empty"));
  EXPECT_LT(header.find("e.empty"), header.find("z.f32"));
  EXPECT_LT(header.find("z.f32"), header.find("h.f16"));
  EXPECT_LT(header.find("h.f16"), header.find("a.u8"));
  EXPECT_EQ(bytes.size(), 8 + n + 8 + 12 + 4 + 5);

  const SafeTensors back = ReadSafetensors(path);
  EXPECT_EQ(back.source, path);
  EXPECT_EQ(back.metadata, st.metadata);
  ASSERT_EQ(back.tensors.size(), st.tensors.size());
  for (const auto& [name, t] : st.tensors) {
    const TensorData& b = back.at(name);
    EXPECT_EQ(b.dtype, t.dtype) << name;
    EXPECT_EQ(b.shape, t.shape) << name;
    EXPECT_EQ(b.bytes, t.bytes) << name;
  }
  EXPECT_EQ(back.at("m.i64").ToFloat(), std::vector<float>{-7.0f});
  EXPECT_EQ(back.at("h.f16").ToFloat(), (std::vector<float>{0.5f, -1.0f}));
}

TEST(Safetensors, AverageIsTheElementwiseMeanAndRefusesOtherModels) {
  SafeTensors a, b, c;
  a.tensors["w"] = TensorData::FromFloat({1, 2, -3}, {3});
  b.tensors["w"] = TensorData::FromFloat({3, 6, 1}, {3});
  c.tensors["w"] = TensorData::FromFloat({2, 1, 5}, {3});
  a.tensors["h"] = TensorData::FromFloatAsF16({0.5f, -1.0f}, {2});
  b.tensors["h"] = TensorData::FromFloatAsF16({1.5f, 2.0f}, {2});
  c.tensors["h"] = TensorData::FromFloatAsF16({1.0f, 0.5f}, {2});
  for (SafeTensors* f : {&a, &b, &c}) f->tensors["step"] = TensorData::FromInt64({7}, {});
  a.metadata["note"] = "first";
  b.metadata["note"] = "second";
  a.source = "a.safetensors", b.source = "b.safetensors", c.source = "c.safetensors";
  const SafeTensors mean = AverageSafetensors({a, b, c});
  EXPECT_EQ(mean.at("w").dtype, DType::F32);
  EXPECT_EQ(mean.at("w").ToFloat(), (std::vector<float>{2, 3, 1}));
  EXPECT_EQ(mean.at("h").dtype, DType::F16);
  EXPECT_EQ(mean.at("h").ToFloat(), (std::vector<float>{1.0f, 0.5f}));
  EXPECT_EQ(mean.at("step").ToFloat(), std::vector<float>{7});
  EXPECT_EQ(mean.metadata.at("note"), "first");
  // One file is its own average.
  EXPECT_EQ(AverageSafetensors({b}).at("w").bytes, b.at("w").bytes);

  auto refused = [&](SafeTensors other, const std::string& expected) {
    other.source = "other.safetensors";
    try {
      AverageSafetensors({a, other});
      ADD_FAILURE() << "accepted: " << expected;
    } catch (const Error& e) {
      EXPECT_NE(std::string(e.what()).find("other.safetensors"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(expected), std::string::npos) << e.what();
    }
  };
  SafeTensors shape = b, dtype = b, missing = b, integer = b, extra = b;
  shape.tensors["w"] = TensorData::FromFloat({1, 2, 3}, {1, 3});
  dtype.tensors["w"] = TensorData::FromFloatAsF16({1, 2, 3}, {3});
  missing.tensors.erase("w");
  missing.tensors["v"] = TensorData::FromFloat({1, 2, 3}, {3});
  integer.tensors["step"] = TensorData::FromInt64({8}, {});
  extra.tensors["x"] = TensorData::FromFloat({1}, {1});
  refused(shape, "'w'");
  refused(dtype, "'w'");
  refused(missing, "no tensor 'w'");
  refused(integer, "'step' differs");
  refused(extra, "4 tensors");
  EXPECT_THROW(AverageSafetensors({}), Error);
}

TEST(Safetensors, WriterRejectsInconsistentTensor) {
  const std::string dir = test::TempDir("safetensors-bad-write");
  SafeTensors st;
  TensorData t = TensorData::FromFloat({1, 2}, {2});
  t.shape = {3};
  st.tensors["bad"] = t;
  EXPECT_THROW(WriteSafetensors(dir + "/bad.safetensors", st), Error);
  EXPECT_FALSE(std::filesystem::exists(dir + "/bad.safetensors"));
  EXPECT_THROW(TensorData::FromFloat({1, 2, 3}, {2, 2}), Error);
}

TEST(Safetensors, ToFloatAllDtypes) {
  auto make = [](DType dtype, std::vector<uint8_t> bytes) {
    TensorData t;
    t.dtype = dtype;
    t.shape = {static_cast<int64_t>(bytes.size() / DTypeSize(dtype))};
    t.bytes = std::move(bytes);
    return t.ToFloat();
  };
  EXPECT_EQ(make(DType::F64, {0, 0, 0, 0, 0, 0, 0xf8, 0x3f}), std::vector<float>{1.5f});
  EXPECT_EQ(make(DType::F32, {0, 0, 0x80, 0xbf}), std::vector<float>{-1.0f});
  EXPECT_EQ(make(DType::F16, {0x00, 0x3c}), std::vector<float>{1.0f});
  EXPECT_EQ(make(DType::BF16, {0xc0, 0x3f}), std::vector<float>{1.5f});
  EXPECT_EQ(make(DType::I64, {0xfe, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0xff}), std::vector<float>{-2.0f});
  EXPECT_EQ(make(DType::I32, {0x00, 0x01, 0, 0}), std::vector<float>{256.0f});
  EXPECT_EQ(make(DType::I16, {0xff, 0xff}), std::vector<float>{-1.0f});
  EXPECT_EQ(make(DType::I8, {0x80}), std::vector<float>{-128.0f});
  EXPECT_EQ(make(DType::U8, {0x80}), std::vector<float>{128.0f});
  EXPECT_EQ(make(DType::BOOL, {0, 1}), (std::vector<float>{0.0f, 1.0f}));
  EXPECT_STREQ(DTypeName(DType::BF16), "BF16");
  EXPECT_EQ(DTypeSize(DType::F64), 8u);
  EXPECT_EQ(DTypeSize(DType::BOOL), 1u);
}

TEST(Safetensors, ReadsSharedFixtures) {
  const std::string sp_path = test::SharedFixturePath("superpoint.safetensors");
  const std::string lg_path = test::SharedFixturePath("lightglue.safetensors");
  if (sp_path.empty()) GTEST_SKIP() << test::AbsentFromShared("fixtures/superpoint.safetensors");
  if (lg_path.empty()) GTEST_SKIP() << test::AbsentFromShared("fixtures/lightglue.safetensors");
  const SafeTensors sp = ReadSafetensors(sp_path);
  const TensorData& w = sp.at("conv1a.weight");
  EXPECT_EQ(w.dtype, DType::F32);
  EXPECT_EQ(w.shape, (std::vector<int64_t>{64, 1, 3, 3}));
  const TensorData& rgb = sp.at("input_rgb_u8");
  EXPECT_EQ(rgb.dtype, DType::U8);
  EXPECT_EQ(rgb.shape, (std::vector<int64_t>{400, 400, 3}));
  EXPECT_FALSE(sp.metadata.empty());

  const SafeTensors lg = ReadSafetensors(lg_path);
  int f16 = 0;
  for (const auto& entry : lg.tensors) f16 += entry.second.dtype == DType::F16;
  EXPECT_GT(f16, 0);

  // Writing the superpoint fixture back gives the same tensors and metadata; the layout rule is the
  // fixtures' own, so the file is byte-identical apart from the header's key order.
  const std::string out = test::TempDir("safetensors-fixture") + "/superpoint.safetensors";
  WriteSafetensors(out, sp);
  const SafeTensors back = ReadSafetensors(out);
  EXPECT_EQ(back.metadata, sp.metadata);
  ASSERT_EQ(back.tensors.size(), sp.tensors.size());
  for (const auto& [name, t] : sp.tensors) {
    const TensorData& b = back.at(name);
    EXPECT_EQ(b.dtype, t.dtype) << name;
    EXPECT_EQ(b.shape, t.shape) << name;
    EXPECT_TRUE(b.bytes == t.bytes) << name;
  }
  EXPECT_EQ(std::filesystem::file_size(out), std::filesystem::file_size(sp_path));
}

TEST(Half, KnownValues) {
  EXPECT_EQ(FloatToHalf(1.0f), 0x3C00);
  EXPECT_EQ(FloatToHalf(-2.0f), 0xC000);
  EXPECT_EQ(FloatToHalf(65504.0f), 0x7BFF);
  EXPECT_EQ(FloatToHalf(0.0f), 0x0000);
  EXPECT_EQ(FloatToHalf(-0.0f), 0x8000);
  EXPECT_EQ(FloatToHalf(std::ldexp(1.0f, -24)), 0x0001);  // smallest subnormal
  EXPECT_EQ(FloatToHalf(std::ldexp(1.0f, -14)), 0x0400);  // smallest normal
  EXPECT_EQ(FloatToHalf(std::numeric_limits<float>::infinity()), 0x7C00);
  EXPECT_EQ(FloatToHalf(-std::numeric_limits<float>::infinity()), 0xFC00);
  EXPECT_EQ(FloatToHalf(1e10f), 0x7C00);
  EXPECT_EQ(FloatToHalf(65520.0f), 0x7C00);  // halfway to the next binade rounds to infinity
  EXPECT_EQ(FloatToHalf(65519.0f), 0x7BFF);
  const uint16_t nan = FloatToHalf(std::numeric_limits<float>::quiet_NaN());
  EXPECT_EQ(nan & 0x7C00, 0x7C00);
  EXPECT_NE(nan & 0x03FF, 0);
  EXPECT_EQ(FloatToHalf(1e-10f), 0x0000);

  EXPECT_EQ(HalfToFloat(0x3C00), 1.0f);
  EXPECT_EQ(HalfToFloat(0xC000), -2.0f);
  EXPECT_EQ(HalfToFloat(0x7BFF), 65504.0f);
  EXPECT_EQ(HalfToFloat(0x0001), std::ldexp(1.0f, -24));
  EXPECT_EQ(HalfToFloat(0x03FF), std::ldexp(1023.0f, -24));
  EXPECT_EQ(HalfToFloat(0x7C00), std::numeric_limits<float>::infinity());
  EXPECT_EQ(HalfToFloat(0xFC00), -std::numeric_limits<float>::infinity());
  EXPECT_TRUE(std::isnan(HalfToFloat(0x7E00)));
  EXPECT_TRUE(std::signbit(HalfToFloat(0x8000)));
}

TEST(Half, RoundsToNearestEven) {
  // 1 + 2^-11 is halfway between 1 and 1 + 2^-10: ties to the even mantissa (1.0).
  EXPECT_EQ(FloatToHalf(1.0f + std::ldexp(1.0f, -11)), 0x3C00);
  // 1 + 3 * 2^-11 is halfway between 0x3C01 and 0x3C02: ties to 0x3C02.
  EXPECT_EQ(FloatToHalf(1.0f + 3 * std::ldexp(1.0f, -11)), 0x3C02);
  // Just above the tie rounds up.
  EXPECT_EQ(FloatToHalf(std::nextafter(1.0f + std::ldexp(1.0f, -11), 2.0f)), 0x3C01);
  // Subnormal ties: 1.5 and 2.5 units of 2^-24 go to 2; 0.5 units goes to 0.
  EXPECT_EQ(FloatToHalf(std::ldexp(1.5f, -24)), 0x0002);
  EXPECT_EQ(FloatToHalf(std::ldexp(2.5f, -24)), 0x0002);
  EXPECT_EQ(FloatToHalf(std::ldexp(1.0f, -25)), 0x0000);
  EXPECT_EQ(FloatToHalf(std::nextafter(std::ldexp(1.0f, -25), 1.0f)), 0x0001);
  // Rounding the largest subnormal up gives the smallest normal.
  EXPECT_EQ(FloatToHalf(std::ldexp(1023.75f, -24)), 0x0400);
}

TEST(Half, EveryHalfRoundTrips) {
  for (uint32_t h = 0; h < 0x10000; ++h) {
    const float f = HalfToFloat(static_cast<uint16_t>(h));
    if (std::isnan(f)) continue;
    ASSERT_EQ(FloatToHalf(f), h) << std::hex << h;
  }
}

}  // namespace
}  // namespace mapglue
