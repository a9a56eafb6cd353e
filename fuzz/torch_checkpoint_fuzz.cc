// libFuzzer target: the PyTorch checkpoint reader (core/torch_checkpoint.h: a zip with a pickle
// program) on arbitrary bytes. A bad file must be an Error naming it, never a crash, an endless
// loop or another exception (libtorch's c10::Error included).
#include <cstddef>
#include <cstdint>

#include "fuzz_util.h"
#include "mapglue/core/error.h"
#include "mapglue/core/torch_checkpoint.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string path = mapglue::fuzz::WriteInput("input.pt", data, size);
  try {
    const mapglue::SafeTensors file = mapglue::ReadTorchCheckpoint(path);
    for (const auto& [name, tensor] : file.tensors)
      if (tensor.bytes.size() != static_cast<size_t>(tensor.numel()) * mapglue::DTypeSize(tensor.dtype))
        __builtin_trap();
  } catch (const mapglue::Error&) {
  }
  return 0;
}
