#include "mapglue/register/feature_cache.h"

#include <cstring>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <sstream>
#include <system_error>

#include "mapglue/core/error.h"
#include "mapglue/core/files.h"

namespace mapglue {

namespace fs = std::filesystem;

namespace {

// Versions: 2 with the dense descriptor map; 3 the fine map; 4 its temperature; 5 keypoints only
// where the image has signal (features/signal_mask.h), so entries of older extractions are recomputed.
constexpr char kMagic[] = "MAPGLUE-FEATURES 5\n";

uint64_t Fnv1a(const char* data, size_t n) {
  uint64_t h = 1469598103934665603ull;
  for (size_t i = 0; i < n; ++i) h = (h ^ static_cast<unsigned char>(data[i])) * 1099511628211ull;
  return h;
}

template <typename T>
void Put(std::string* out, const T& v) {
  out->append(reinterpret_cast<const char*>(&v), sizeof(T));
}

void PutBytes(std::string* out, const void* data, size_t n) {
  out->append(static_cast<const char*>(data), n);
}

void PutMat(std::string* out, const cv::Mat& m) {
  const cv::Mat c = m.isContinuous() ? m : m.clone();
  Put(out, static_cast<int32_t>(c.rows));
  Put(out, static_cast<int32_t>(c.cols));
  Put(out, static_cast<int32_t>(c.type()));
  PutBytes(out, c.data, c.total() * c.elemSize());
}

// Reads from a byte string, failing (not throwing) past its end.
class Reader {
 public:
  explicit Reader(const std::string& s, size_t end) : s_(s), end_(end) {}
  template <typename T>
  bool Get(T* v) {
    return Bytes(v, sizeof(T));
  }
  bool Bytes(void* out, size_t n) {
    if (n > end_ - pos_) return false;
    std::memcpy(out, s_.data() + pos_, n);
    pos_ += n;
    return true;
  }
  size_t left() const { return end_ - pos_; }

 private:
  const std::string& s_;
  size_t end_, pos_ = 0;
};

bool GetMat(Reader* in, cv::Mat* m) {
  int32_t rows = 0, cols = 0, type = 0;
  if (!in->Get(&rows) || !in->Get(&cols) || !in->Get(&type)) return false;
  if (rows < 0 || cols < 0 || (type != CV_32F && type != CV_8U)) return false;
  if (rows == 0 || cols == 0) {
    *m = cv::Mat();
    return true;
  }
  const size_t n = static_cast<size_t>(rows) * cols * CV_ELEM_SIZE(type);
  if (n > in->left()) return false;
  *m = cv::Mat(rows, cols, type);
  return in->Bytes(m->data, n);
}

// Memory an entry holds.
int64_t HeldBytes(const std::vector<Features>& features) {
  int64_t bytes = 0;
  for (const Features& f : features)
    bytes +=
        static_cast<int64_t>(f.keypoints.size() * 3 * sizeof(float) + f.descriptors.total() * f.descriptors.elemSize() +
                             f.semantic.total() * f.semantic.elemSize() + f.dense.total() * f.dense.elemSize() +
                             f.fine.total() * f.fine.elemSize());
  return bytes;
}

}  // namespace

std::string FileIdentity(const std::string& path) {
  std::error_code ec;
  const fs::path absolute = fs::absolute(path, ec);
  Require(!ec && fs::is_regular_file(absolute, ec), path, ": cannot identify the file for the feature cache");
  const auto size = fs::file_size(absolute, ec);
  Require(!ec, path, ": cannot read the file's size: ", ec.message());
  const auto mtime = fs::last_write_time(absolute, ec);
  Require(!ec, path, ": cannot read the file's modification time: ", ec.message());
  std::ostringstream s;
  s << "path=" << absolute.lexically_normal().string() << ";size=" << size
    << ";mtime=" << mtime.time_since_epoch().count();
  return s.str();
}

std::string FeatureEntryBytes(const std::string& key, const std::vector<Features>& features) {
  std::string out(kMagic);
  Put(&out, static_cast<uint64_t>(key.size()));
  out += key;
  Put(&out, static_cast<uint32_t>(features.size()));
  for (const Features& f : features) {
    Require(f.scores.size() == f.keypoints.size(), "feature cache: keypoints and scores differ in number");
    Put(&out, static_cast<int32_t>(f.image_size.width));
    Put(&out, static_cast<int32_t>(f.image_size.height));
    Put(&out, static_cast<uint64_t>(f.keypoints.size()));
    PutBytes(&out, f.keypoints.data(), f.keypoints.size() * sizeof(cv::Point2f));
    PutBytes(&out, f.scores.data(), f.scores.size() * sizeof(float));
    PutMat(&out, f.descriptors);
    PutMat(&out, f.semantic);
    Put(&out, static_cast<int32_t>(f.cells.width));
    Put(&out, static_cast<int32_t>(f.cells.height));
    Put(&out, f.dense_scale.x);
    Put(&out, f.dense_scale.y);
    PutMat(&out, f.dense);
    Put(&out, static_cast<int32_t>(f.fine_size.width));
    Put(&out, static_cast<int32_t>(f.fine_size.height));
    Put(&out, f.fine_temperature);
    PutMat(&out, f.fine);
  }
  Put(&out, static_cast<uint64_t>(out.size() + sizeof(uint64_t)));  // the length up to the checksum
  Put(&out, Fnv1a(out.data(), out.size()));
  return out;
}

bool ParseFeatureEntry(const std::string& bytes, const std::string& key, std::vector<Features>* features,
                       std::string* why) {
  const size_t magic = sizeof(kMagic) - 1, trailer = 2 * sizeof(uint64_t);
  if (bytes.size() < magic + trailer || bytes.compare(0, magic, kMagic) != 0) {
    *why = "not a feature cache entry (bad header)";
    return false;
  }
  uint64_t length = 0, sum = 0;
  std::memcpy(&length, bytes.data() + bytes.size() - trailer, sizeof length);
  std::memcpy(&sum, bytes.data() + bytes.size() - sizeof sum, sizeof sum);
  if (length != bytes.size() - sizeof sum || length < magic + sizeof(uint64_t)) {
    *why = "truncated or extended (its length does not match)";
    return false;
  }
  if (Fnv1a(bytes.data(), bytes.size() - sizeof sum) != sum) {
    *why = "corrupt (checksum mismatch)";
    return false;
  }
  Reader in(bytes, bytes.size() - trailer);
  std::string dummy(magic, '\0');
  in.Bytes(dummy.data(), magic);
  uint64_t key_size = 0;
  if (!in.Get(&key_size) || key_size > in.left()) {
    *why = "corrupt (bad key length)";
    return false;
  }
  std::string stored(key_size, '\0');
  in.Bytes(stored.data(), key_size);
  if (stored != key) {
    *why = "stale (written for other inputs or settings: " + stored + ")";
    return false;
  }
  uint32_t count = 0;
  if (!in.Get(&count) || count > 64) {
    *why = "corrupt (bad member count)";
    return false;
  }
  std::vector<Features> out(count);
  for (Features& f : out) {
    int32_t w = 0, h = 0;
    uint64_t n = 0;
    if (!in.Get(&w) || !in.Get(&h) || !in.Get(&n) || w < 0 || h < 0 || n > in.left() / (3 * sizeof(float))) {
      *why = "corrupt (bad keypoint count)";
      return false;
    }
    f.image_size = {w, h};
    f.keypoints.resize(n);
    f.scores.resize(n);
    if (!in.Bytes(f.keypoints.data(), n * sizeof(cv::Point2f)) || !in.Bytes(f.scores.data(), n * sizeof(float)) ||
        !GetMat(&in, &f.descriptors) || !GetMat(&in, &f.semantic) ||
        (!f.descriptors.empty() && static_cast<uint64_t>(f.descriptors.rows) != n) ||
        (!f.semantic.empty() && static_cast<uint64_t>(f.semantic.rows) != n)) {
      *why = "corrupt (bad descriptors)";
      return false;
    }
    int32_t cw = 0, ch = 0;
    if (!in.Get(&cw) || !in.Get(&ch) || !in.Get(&f.dense_scale.x) || !in.Get(&f.dense_scale.y) ||
        !GetMat(&in, &f.dense) || cw < 0 || ch < 0 ||
        (!f.dense.empty() && static_cast<int64_t>(f.dense.rows) != static_cast<int64_t>(cw) * ch)) {
      *why = "corrupt (bad dense map)";
      return false;
    }
    f.cells = {cw, ch};
    int32_t fw = 0, fh = 0;
    if (!in.Get(&fw) || !in.Get(&fh) || !in.Get(&f.fine_temperature) || !GetMat(&in, &f.fine) || fw < 0 || fh < 0 ||
        !(f.fine_temperature > 0) ||
        (!f.fine.empty() && static_cast<int64_t>(f.fine.cols) != static_cast<int64_t>(fw) * fh)) {
      *why = "corrupt (bad fine map)";
      return false;
    }
    f.fine_size = {fw, fh};
  }
  if (in.left() != 0) {
    *why = "corrupt (trailing bytes)";
    return false;
  }
  *features = std::move(out);
  return true;
}

FeatureCache::FeatureCache(std::string dir, int64_t memory_bytes) : dir_(std::move(dir)), memory_bytes_(memory_bytes) {
  Require(memory_bytes_ >= 0, "feature cache: memory bound must be >= 0");
  if (dir_.empty()) return;
  std::error_code ec;
  fs::create_directories(dir_, ec);
  Require(fs::is_directory(dir_), dir_, ": cannot create the feature cache folder",
          ec ? ": " + ec.message() : std::string());
}

std::string FeatureCache::PathOf(const std::string& key) const {
  std::ostringstream name;
  name << std::hex << std::setw(16) << std::setfill('0') << Fnv1a(key.data(), key.size()) << ".features";
  return (fs::path(dir_) / name.str()).string();
}

FeatureCache::Entry FeatureCache::Get(const std::string& key, const std::function<std::vector<Features>()>& compute,
                                      std::vector<std::string>* warnings) {
  const auto it = memory_.find(key);
  if (it != memory_.end()) {
    ++stats_.memory_hits;
    return it->second;
  }
  if (!dir_.empty()) {
    const std::string path = PathOf(key);
    std::ifstream in(path, std::ios::binary);
    if (in) {
      const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
      std::vector<Features> read;
      std::string why;
      if (ParseFeatureEntry(bytes, key, &read, &why)) {
        ++stats_.disk_hits;
        auto entry = std::make_shared<const std::vector<Features>>(std::move(read));
        Remember(key, entry);
        return entry;
      }
      ++stats_.rejected;
      if (warnings) warnings->push_back(path + ": feature cache entry " + why + "; recomputed");
    }
  }
  auto entry = std::make_shared<const std::vector<Features>>(compute());
  ++stats_.computed;
  if (!dir_.empty()) {
    const std::string bytes = FeatureEntryBytes(key, *entry);
    WriteAtomically(PathOf(key), [&](const std::string& tmp) {
      std::ofstream out(tmp, std::ios::binary);
      out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
      Require(out.good(), tmp, ": cannot write the feature cache entry");
    });
  }
  Remember(key, entry);
  return entry;
}

void FeatureCache::Remember(const std::string& key, const Entry& entry) {
  const int64_t bytes = HeldBytes(*entry);
  while (!order_.empty() && held_bytes_ + bytes > memory_bytes_) {
    const auto old = memory_.find(order_.front());
    held_bytes_ -= HeldBytes(*old->second);
    memory_.erase(old);
    order_.pop_front();
  }
  memory_[key] = entry;
  order_.push_back(key);
  held_bytes_ += bytes;
}

}  // namespace mapglue
