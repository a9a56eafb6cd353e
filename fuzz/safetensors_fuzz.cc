// libFuzzer target: the safetensors reader (core/safetensors.h) on arbitrary bytes. A bad file must
// be an Error, never a crash, a read out of bounds or another exception; a file it accepts must
// convert to floats and write back to a file that reads the same.
#include <cstddef>
#include <cstdint>
#include <vector>

#include "fuzz_util.h"
#include "mapglue/core/error.h"
#include "mapglue/core/safetensors.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace mapglue;
  const std::vector<char> bytes(data, data + size);
  SafeTensors file;
  try {
    file = ParseSafetensors(bytes, "fuzz input");
  } catch (const Error&) {
    return 0;
  }
  for (const auto& [name, tensor] : file.tensors) {
    if (tensor.numel() > (1 << 20)) continue;
    (void)tensor.ToFloat();
  }
  const std::string path = (fuzz::WorkDir() / "roundtrip.safetensors").string();
  WriteSafetensors(path, file);
  const SafeTensors back = ReadSafetensors(path);
  if (back.tensors.size() != file.tensors.size() || back.metadata != file.metadata) __builtin_trap();
  for (const auto& [name, tensor] : file.tensors)
    if (back.at(name).bytes != tensor.bytes || back.at(name).shape != tensor.shape) __builtin_trap();
  return 0;
}
