// REF's features per window (and ensemble member), computed once and reused across the sources of
// a batch, and kept on disk (one file per entry) for later runs when a folder is given.
//
//   FeatureCache cache("cache_dir");  // "" : memory only
//   auto f = cache.Get(key, [&] { return std::vector<Features>{matcher.MemberFeatures(window_image, i)}; });
//
// The key must describe everything that decides the features (FileIdentity of REF and of the
// model files, the window, its resolution, the member's FeatureSignature); a disk entry stores
// its key, its size and a checksum, so that a stale, truncated or corrupt file is detected,
// recomputed and rewritten (with a warning naming it). Entries are written to a temporary file and
// renamed.
#pragma once

#include <cstdint>
#include <functional>
#include <list>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include "mapglue/features/features.h"

namespace mapglue {

struct FeatureCacheStats {
  int computed = 0;     // extractions run (misses, and entries found bad)
  int memory_hits = 0;  // reused within this process
  int disk_hits = 0;    // read from the cache folder
  int rejected = 0;     // disk entries found stale or corrupt (then recomputed)
};

// "path=<absolute path>;size=<bytes>;mtime=<ns>" of a file, for cache keys; throws Error naming
// the file when it cannot be queried.
std::string FileIdentity(const std::string& path);

// The binary form of a disk entry and its reader (exposed for tests). ParseFeatureEntry returns
// false with `why` when the bytes are not a whole entry for `key`.
std::string FeatureEntryBytes(const std::string& key, const std::vector<Features>& features);
bool ParseFeatureEntry(const std::string& bytes, const std::string& key, std::vector<Features>* features,
                       std::string* why);

class FeatureCache {
 public:
  using Entry = std::shared_ptr<const std::vector<Features>>;
  // dir: the cache folder ("" = memory only; created when missing). memory_bytes bounds what is
  // held in memory (the oldest entries go first; with a folder they are read back from disk).
  explicit FeatureCache(std::string dir = "", int64_t memory_bytes = int64_t(512) << 20);
  const std::string& dir() const { return dir_; }
  // The entry of `key`: from memory, from the folder, or compute() (then stored in both).
  // Warnings (a bad disk entry) are appended to *warnings when given.
  Entry Get(const std::string& key, const std::function<std::vector<Features>()>& compute,
            std::vector<std::string>* warnings = nullptr);
  // The folder's file for `key`.
  std::string PathOf(const std::string& key) const;
  const FeatureCacheStats& stats() const { return stats_; }

 private:
  void Remember(const std::string& key, const Entry& entry);

  std::string dir_;
  int64_t memory_bytes_, held_bytes_ = 0;
  std::map<std::string, Entry> memory_;
  std::list<std::string> order_;  // oldest first
  FeatureCacheStats stats_;
};

}  // namespace mapglue
