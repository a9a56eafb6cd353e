#include "mapglue/core/tensor_cache.h"

#include <c10/core/Allocator.h>
#include <c10/core/CPUAllocator.h>
#include <sys/mman.h>

#include <cerrno>
#include <cstdlib>
#include <map>
#include <mutex>
#include <new>
#include <unordered_map>

#include "mapglue/core/error.h"

namespace mapglue {

namespace {

constexpr size_t kMiB = size_t{1} << 20;
constexpr size_t kHugePage = 2 * kMiB;
constexpr size_t kSmallStep = 64 * 1024;

// Blocks of at least kMinBytes kept after their tensor is freed and handed to the next tensor of
// about their size: a network's forward pass allocates the same large activations image after
// image, and a fresh allocation of that size costs page faults on every byte (with glibc, an
// mmap per block above its threshold). Blocks of 2 MiB and more are 2 MiB aligned and advised as
// transparent huge pages. Smaller allocations go to libtorch's own allocator.
class TensorCache final : public c10::Allocator {
 public:
  TensorCache(c10::Allocator* fallback, size_t cap_bytes)
      : fallback_(fallback), fallback_deleter_(fallback->raw_deleter()), cap_(cap_bytes) {}

  c10::DataPtr allocate(size_t n) const override {
    if (n < kMinBytes) return fallback_->allocate(n);
    const size_t want = Rounded(n);
    void* data = nullptr;
    {
      std::lock_guard<std::mutex> lock(mutex_);
      // Best fit among the free blocks, at most an eighth larger than asked.
      const auto it = free_.lower_bound(want);
      if (it != free_.end() && it->first <= want + want / 8) {
        data = it->second;
        live_.emplace(data, it->first);
        cached_ -= it->first;
        free_.erase(it);
      }
    }
    if (!data) {
      data = Fresh(want);
      std::lock_guard<std::mutex> lock(mutex_);
      live_.emplace(data, want);
    }
    return {data, data, &Release, c10::Device(c10::DeviceType::CPU)};
  }

  // libtorch's raw_allocate/raw_deallocate pass the data pointer alone to this deleter, for
  // blocks of both kinds.
  c10::DeleterFnPtr raw_deleter() const override { return &Release; }

  TensorCacheStats Stats() const {
    std::lock_guard<std::mutex> lock(mutex_);
    return {cached_, cap_, free_.size()};
  }

  static TensorCache* instance;

 private:
  static constexpr size_t kMinBytes = 256 * 1024;

  static size_t Rounded(size_t n) {
    const size_t step = n >= kHugePage ? kHugePage : kSmallStep;
    return (n + step - 1) / step * step;
  }

  static void* Fresh(size_t size) {
    const size_t align = size >= kHugePage ? kHugePage : 64;
    void* p = std::aligned_alloc(align, size);
    if (!p) throw std::bad_alloc();
#ifdef MADV_HUGEPAGE
    if (size >= kHugePage) madvise(p, size, MADV_HUGEPAGE);  // advice only: a refusal changes nothing
#endif
    return p;
  }

  static void Release(void* data) { instance->Give(data); }

  void Give(void* data) const {
    {
      std::lock_guard<std::mutex> lock(mutex_);
      const auto it = live_.find(data);
      if (it != live_.end()) {
        const size_t size = it->second;
        live_.erase(it);
        if (cached_ + size <= cap_) {
          free_.emplace(size, data);
          cached_ += size;
          return;
        }
      } else {
        fallback_deleter_(data);  // one of the fallback's, through raw_deallocate
        return;
      }
    }
    std::free(data);
  }

  c10::Allocator* fallback_;
  c10::DeleterFnPtr fallback_deleter_;
  size_t cap_;
  mutable std::mutex mutex_;
  mutable std::multimap<size_t, void*> free_;     // size: block
  mutable std::unordered_map<void*, size_t> live_;  // block: size, for the blocks in use
  mutable size_t cached_ = 0;
};

TensorCache* TensorCache::instance = nullptr;

// MAPGLUE_TENSOR_CACHE_MB: the cap in MiB (0 turns the cache off); unset: the default.
size_t CapFromEnvironment() {
  const char* env = std::getenv("MAPGLUE_TENSOR_CACHE_MB");
  if (!env || !*env) return kDefaultTensorCacheMiB * kMiB;
  char* end = nullptr;
  errno = 0;
  const long long mb = std::strtoll(env, &end, 10);
  Require(*end == '\0' && errno == 0 && mb >= 0 && mb <= (1ll << 20),
          "MAPGLUE_TENSOR_CACHE_MB must be a whole number of MiB from 0 (off) to 1048576, not '", env, "'");
  return static_cast<size_t>(mb) * kMiB;
}

}  // namespace

void InstallTensorCache() {
  static std::once_flag once;
  std::call_once(once, [] {
    const size_t cap = CapFromEnvironment();  // checked in every build
#if defined(__SANITIZE_ADDRESS__)
    (void)cap;
    return;  // ASan must see every allocation and free to find misuse of tensor memory
#else
    c10::Allocator* fallback = c10::GetCPUAllocator();
    if (cap == 0 || fallback->raw_deleter() == nullptr) return;
    // Never destroyed: tensors still alive at exit hand their blocks back to it.
    TensorCache::instance = new TensorCache(fallback, cap);
    c10::SetCPUAllocator(TensorCache::instance, /*priority=*/1);
#endif
  });
}

TensorCacheStats TensorCacheState() {
  return TensorCache::instance ? TensorCache::instance->Stats() : TensorCacheStats{};
}

}  // namespace mapglue
