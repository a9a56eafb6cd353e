#include "mapglue/core/torch_checkpoint.h"

#include <caffe2/serialize/inline_container.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <filesystem>
#include <fstream>

#include "mapglue/core/error.h"
#include "mapglue/core/torch_util.h"
#include "test_util.h"

namespace mapglue {
namespace {

void WriteBytes(const std::string& path, const std::vector<char>& bytes) {
  std::ofstream(path, std::ios::binary).write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
}

// Expects ReadTorchCheckpoint(path) to throw an Error naming the file and containing `part`.
void ExpectReadError(const std::string& path, const std::string& part) {
  try {
    ReadTorchCheckpoint(path);
    FAIL() << "no error; expected one containing '" << part << "'";
  } catch (const Error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find(path), std::string::npos) << msg;
    EXPECT_NE(msg.find(part), std::string::npos) << msg;
  }
}

TEST(TorchCheckpoint, ReadsTensorsOfEveryDtypeAndViewsOfOneStorage) {
  // torch::pickle_save writes the zip format of torch.save (data.pkl with _rebuild_tensor_v2 and
  // storages by persistent id), so it stands in for a file made by Python.
  const torch::Tensor base = torch::arange(12, torch::kFloat32).view({3, 4});
  c10::Dict<std::string, torch::Tensor> dict;
  dict.insert("conv.weight", base);
  dict.insert("conv.bias", torch::tensor({-1.5, 2.25}, torch::kFloat64));
  dict.insert("bn.num_batches_tracked", torch::tensor(7, torch::kLong));
  dict.insert("half", torch::tensor({0.5f, -3.0f}).to(torch::kFloat16));
  dict.insert("flags", torch::tensor({true, false, true}));
  dict.insert("column", base.select(1, 2));  // a strided view: [2, 6, 10]
  const std::string path = test::TempDir("torch_checkpoint") + "/state.pth";
  WriteBytes(path, torch::pickle_save(c10::IValue(dict)));

  const SafeTensors file = ReadTorchCheckpoint(path);
  EXPECT_EQ(file.source, path);
  ASSERT_EQ(file.tensors.size(), 6u);
  EXPECT_TRUE(torch::equal(ToTorch(file.at("conv.weight")), base));
  EXPECT_EQ(file.at("conv.bias").dtype, DType::F64);
  EXPECT_TRUE(torch::equal(ToTorch(file.at("conv.bias")), torch::tensor({-1.5, 2.25}, torch::kFloat64)));
  EXPECT_EQ(file.at("bn.num_batches_tracked").dtype, DType::I64);
  EXPECT_TRUE(file.at("bn.num_batches_tracked").shape.empty());
  EXPECT_EQ(ToTorch(file.at("bn.num_batches_tracked")).item<int64_t>(), 7);
  EXPECT_EQ(file.at("half").dtype, DType::F16);
  EXPECT_EQ(file.at("half").ToFloat(), (std::vector<float>{0.5f, -3.0f}));
  EXPECT_EQ(file.at("flags").dtype, DType::BOOL);
  EXPECT_EQ(file.at("column").ToFloat(), (std::vector<float>{2, 6, 10}));
}

TEST(TorchCheckpoint, ErrorsNameTheFileAndTheProblem) {
  const std::string dir = test::TempDir("torch_checkpoint_errors");
  ExpectReadError(dir + "/absent.pth", "no such file");
  WriteBytes(dir + "/legacy.pth", {'\x80', '\x02', '\x8a', '\x0a'});  // how a pre-1.6 file starts
  ExpectReadError(dir + "/legacy.pth", "not a zip checkpoint");
  {
    // A zip without data.pkl.
    caffe2::serialize::PyTorchStreamWriter writer(dir + "/other.pth");
    const char text[] = "x";
    writer.writeRecord("notes.txt", text, 1);
    writer.writeEndOfFile();
  }
  ExpectReadError(dir + "/other.pth", "data.pkl");
  // A bare tensor at the top level is not a state dict.
  WriteBytes(dir + "/tensor.pth", torch::pickle_save(c10::IValue(torch::ones({2}))));
  ExpectReadError(dir + "/tensor.pth", "no dict of tensors");
  // A non-tensor value is named by its key.
  c10::Dict<std::string, int64_t> ints;
  ints.insert("epoch", 3);
  WriteBytes(dir + "/ints.pth", torch::pickle_save(c10::IValue(ints)));
  ExpectReadError(dir + "/ints.pth", "'epoch' is not a tensor");
  // data.pkl's local zip header corrupted (its central directory entry intact, so the zip opens;
  // found by fuzz/torch_checkpoint_fuzz.cc): libtorch's error when the record is read becomes an
  // Error naming the file.
  std::vector<char> bytes = torch::pickle_save(c10::IValue(ints));
  ASSERT_EQ(std::string(bytes.data(), 4), std::string("PK\x03\x04", 4));  // data.pkl's header comes first
  bytes[3] ^= 0x5a;
  WriteBytes(dir + "/header.pth", bytes);
  ExpectReadError(dir + "/header.pth", "not a readable PyTorch zip checkpoint");
  // A directory entry claiming 4 GB for a record of a tiny file: refused before libtorch would
  // allocate it (the fuzzer's second finding).
  bytes = torch::pickle_save(c10::IValue(ints));
  const std::string central("PK\x01\x02", 4);
  const auto entry = std::search(bytes.begin(), bytes.end(), central.begin(), central.end());
  ASSERT_NE(entry, bytes.end());
  for (int i = 0; i < 4; ++i) *(entry + 24 + i) = static_cast<char>(i == 3 ? 0xfa : 0);  // uncompressed size
  WriteBytes(dir + "/huge.pth", bytes);
  ExpectReadError(dir + "/huge.pth", "claims 4194304000 bytes");
}

TEST(TorchCheckpoint, ReadsTheAlikeCheckpoints) {
  const std::string shared = test::SharedDir();
  const std::string path = shared + "/weights/alike/alike-t.pth";
  if (shared.empty() || !std::filesystem::exists(path))
    GTEST_SKIP() << "../shared/weights/alike/alike-t.pth is absent; skipped";
  // torch.save of an OrderedDict state dict (with its _metadata attribute).
  const SafeTensors file = ReadTorchCheckpoint(path);
  EXPECT_EQ(file.tensors.size(), 59u);
  EXPECT_EQ(file.at("block1.conv1.weight").shape, (std::vector<int64_t>{8, 3, 3, 3}));
  EXPECT_EQ(file.at("block1.bn1.num_batches_tracked").dtype, DType::I64);
  EXPECT_EQ(file.at("convhead2.weight").shape, (std::vector<int64_t>{65, 64, 1, 1}));
}

}  // namespace
}  // namespace mapglue
