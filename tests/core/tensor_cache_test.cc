#include "mapglue/core/tensor_cache.h"

#include <c10/core/CPUAllocator.h>
#include <gtest/gtest.h>
#include <torch/torch.h>

#include "mapglue/core/runtime.h"

namespace mapglue {
namespace {

// The cache is installed by InitRuntime unless MAPGLUE_TENSOR_CACHE_MB=0 (or under ASan).
bool CacheOn() {
  InitRuntime();
  return TensorCacheState().cap_bytes > 0;
}

TEST(TensorCache, AFreedLargeBlockServesTheNextTensorOfItsSize) {
  if (!CacheOn()) GTEST_SKIP() << "tensor cache off (MAPGLUE_TENSOR_CACHE_MB=0 or a sanitizer build)";
  const void* first = nullptr;
  {
    torch::Tensor a = torch::ones({3, 1111, 1013});  // 13.5 MB
    first = a.data_ptr();
  }
  const TensorCacheStats held = TensorCacheState();
  EXPECT_GE(held.cached_bytes, size_t{13'500'000});
  torch::Tensor b = torch::zeros({3, 1111, 1013});
  EXPECT_EQ(b.data_ptr(), first);
  EXPECT_EQ(b.sum().item<float>(), 0.0f);  // a reused block holds what the new tensor wrote
  EXPECT_LT(TensorCacheState().cached_bytes, held.cached_bytes);
  // A slightly smaller tensor takes the same block too; a much smaller one does not.
  b = torch::Tensor();
  torch::Tensor c = torch::empty({3, 1100, 1013});
  EXPECT_EQ(c.data_ptr(), first);
  torch::Tensor d = torch::empty({3, 500, 1013});
  EXPECT_NE(d.data_ptr(), first);
}

TEST(TensorCache, KeepsNoMoreThanItsCap) {
  if (!CacheOn()) GTEST_SKIP() << "tensor cache off (MAPGLUE_TENSOR_CACHE_MB=0 or a sanitizer build)";
  const size_t cap = TensorCacheState().cap_bytes;
  const int64_t block = 64 << 20;  // 64 MiB of floats per tensor
  std::vector<torch::Tensor> tensors;
  for (size_t held = 0; held <= cap + (size_t{256} << 20); held += block) tensors.push_back(torch::empty({block / 4}));
  tensors.clear();
  EXPECT_LE(TensorCacheState().cached_bytes, cap);
}

TEST(TensorCache, RawAllocationsOfEverySizeComeBack) {
  if (!CacheOn()) GTEST_SKIP() << "tensor cache off (MAPGLUE_TENSOR_CACHE_MB=0 or a sanitizer build)";
  c10::Allocator* allocator = c10::GetCPUAllocator();
  for (size_t bytes : {size_t{100}, size_t{300'000}, size_t{5'000'000}}) {
    void* p = allocator->raw_allocate(bytes);
    ASSERT_NE(p, nullptr) << bytes;
    static_cast<char*>(p)[bytes - 1] = 1;
    allocator->raw_deallocate(p);
  }
}

}  // namespace
}  // namespace mapglue
