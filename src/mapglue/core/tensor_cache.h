// A cache of large tensor blocks for libtorch's CPU allocations (see tensor_cache.cc).
#pragma once

#include <cstddef>

namespace mapglue {

// The default cap on the bytes the cache keeps free, in MiB.
inline constexpr size_t kDefaultTensorCacheMiB = 1024;

// Makes libtorch's CPU tensors of 256 KiB and more come from a cache of freed blocks (at most
// $MAPGLUE_TENSOR_CACHE_MB MiB kept free, default kDefaultTensorCacheMiB; 0: off). Once per
// process; InitRuntime calls it. Not in AddressSanitizer builds.
void InstallTensorCache();

struct TensorCacheStats {
  size_t cached_bytes = 0;  // free blocks held now
  size_t cap_bytes = 0;     // 0: the cache is not installed
  size_t blocks = 0;        // free blocks held now
};
TensorCacheStats TensorCacheState();

}  // namespace mapglue
