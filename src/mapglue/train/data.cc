#include "mapglue/train/data.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <opencv2/imgproc.hpp>
#include <random>

#include "mapglue/align/refine_homography.h"
#include "mapglue/core/error.h"
#include "mapglue/geometry/transforms.h"
#include "mapglue/io/image.h"
#include "mapglue/train/modality.h"

namespace mapglue {

void DataOptions::Check() const {
  for (const auto& s : sources) {
    Require(s.weight >= 0, "train data: negative weight for ", s.spec);
    Require(s.simulate >= 0 && s.simulate <= 1, "train data: data.sources[].simulate must be in [0, 1], got ",
            s.simulate, " for ", s.spec);
    Require(s.correct_shift >= 0 && s.correct_shift <= 32,
            "train data: data.sources[].correct_shift must be in [0, 32] px, got ", s.correct_shift, " for ", s.spec);
  }
  Require(size >= 32 && size % 8 == 0, "train data: size must be a multiple of 8 and >= 32, got ", size);
  Require(view_scale >= 0, "train data: view_scale must be >= 0 (0 = fit the shorter side), got ", view_scale);
  Require(max_rotation_deg >= 0 && max_rotation_deg <= 180, "train data: max_rotation_deg must be in [0, 180]");
  Require(min_scale > 0 && min_scale <= max_scale, "train data: need 0 < min_scale <= max_scale");
  Require(max_translation >= 0 && perspective >= 0 && perspective < 0.5, "train data: bad translation/perspective");
  Require(curriculum_steps >= 0 && curriculum_start > 0 && curriculum_start <= 1,
          "train data: curriculum_steps must be >= 0 and curriculum_start in (0, 1]");
  Require(swap_probability >= 0 && swap_probability <= 1, "train data: swap_probability must be in [0, 1]");
  Require(brightness >= 0 && contrast >= 0 && contrast < 1 && gamma >= 0 && noise >= 0,
          "train data: photometric ranges must be >= 0 (contrast < 1)");
  Require(blur_probability >= 0 && blur_probability <= 1 && max_blur_sigma >= 0.3,
          "train data: blur_probability in [0, 1], max_blur_sigma >= 0.3");
  Require(workers >= 1 && queue >= 1, "train data: workers and queue must be >= 1");
}

TrainData::TrainData(const DataOptions& options, uint64_t seed) : options_(options), seed_(seed) {
  options.Check();
  Require(!options.sources.empty(), "train data: no dataset in data.sources");
  for (const auto& s : options.sources) {
    Dataset d = OpenDataset(s.spec);
    std::string ranges = s.pairs;
    if (ranges.empty()) {
      const size_t n = std::max<size_t>(1, d.pairs.size() * 8 / 10);
      ranges = "1-" + std::to_string(n);
    }
    d = SelectPairs(d, ranges);
    Require(!d.pairs.empty(), "train data: no pairs selected from ", s.spec);
    std::vector<cv::Point2d> shifts;
    if (s.correct_shift > 0) {
      for (ImagePair& pair : d.pairs) {
        cv::Point2d t =
            BestShift(LoadImage(pair.path0).Gray(), LoadImage(pair.path1).Gray(), pair.H_1_from_0, s.correct_shift);
        // An optimum on the search's edge is no estimate (repeated structure, or more than the
        // radius off): the pair keeps its ground truth.
        if (std::max(std::abs(t.x), std::abs(t.y)) >= s.correct_shift) t = cv::Point2d(0, 0);
        pair.H_1_from_0 = Normalize(Translation(t.x, t.y) * pair.H_1_from_0);
        shifts.push_back(t);
      }
    }
    shifts_.push_back(std::move(shifts));
    datasets_.push_back(std::move(d));
    weights_.push_back(s.weight);
    simulate_.push_back(s.simulate);
  }
  double total = 0;
  for (double w : weights_) total += w;
  Require(total > 0, "train data: the source weights sum to 0");
}

size_t TrainData::pairs() const {
  size_t n = 0;
  for (const auto& d : datasets_) n += d.pairs.size();
  return n;
}

namespace {
uint64_t SplitMix(uint64_t x) {
  x += 0x9E3779B97F4A7C15ull;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ull;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBull;
  return x ^ (x >> 31);
}

double Uniform(std::mt19937_64& rng, double a, double b) {
  return std::uniform_real_distribution<double>(a, b)(rng);
}

// Photometric changes on a CV_32F [0, 1] image.
void Photometric(cv::Mat& img, const DataOptions& o, std::mt19937_64& rng) {
  const double c = Uniform(rng, 1 - o.contrast, 1 + o.contrast);
  const double b = Uniform(rng, -o.brightness, o.brightness);
  img.convertTo(img, CV_32F, c, 0.5 * (1 - c) + b);
  cv::min(cv::max(img, 0.0), 1.0, img);
  const double g = std::exp(Uniform(rng, -o.gamma, o.gamma));
  cv::pow(img, g, img);
  if (Uniform(rng, 0, 1) < o.blur_probability) {
    const double s = Uniform(rng, 0.3, o.max_blur_sigma);
    cv::GaussianBlur(img, img, cv::Size(0, 0), s);
  }
  if (o.noise > 0) {
    cv::Mat noise(img.size(), CV_32F);
    cv::RNG normal(rng());
    normal.fill(noise, cv::RNG::NORMAL, 0.0, Uniform(rng, 0, o.noise));
    img += noise;
  }
  cv::min(cv::max(img, 0.0), 1.0, img);
}

cv::Mat GrayUnit(const Image& image) {
  cv::Mat f;
  image.Gray().convertTo(f, CV_32F, 1.0 / 255);
  return f;
}
}  // namespace

TrainSample TrainData::MakeSample(int64_t step, int index) const {
  const DataOptions& o = options_;
  std::mt19937_64 rng(SplitMix(seed_ ^ SplitMix(static_cast<uint64_t>(step) * 1000003ull + index)));
  std::discrete_distribution<size_t> pick_source(weights_.begin(), weights_.end());
  const size_t source = pick_source(rng);
  const Dataset& d = datasets_[source];
  const ImagePair& pair = d.pairs[std::uniform_int_distribution<size_t>(0, d.pairs.size() - 1)(rng)];
  // Drawn only for sources that simulate, so the samples of the others are those of earlier releases.
  const bool simulated = simulate_[source] > 0 && Uniform(rng, 0, 1) < simulate_[source];
  cv::Mat img0, img1;
  Homography h = pair.H_1_from_0;
  if (simulated) {
    const Image optical = LoadImage(pair.path0);
    img0 = GrayUnit(optical);
    img1 = SimulateModality(optical.rgb, rng);
    h = Homography::eye();
  } else {
    img0 = GrayUnit(LoadImage(pair.path0)), img1 = GrayUnit(LoadImage(pair.path1));
  }
  if (Uniform(rng, 0, 1) < o.swap_probability) std::swap(img0, img1), h = Invert(h);

  // Crop C of view 1: scaled by view_scale (0: shorter side to `size`), a random square window.
  const int s = o.size;
  const double fit = static_cast<double>(s) / std::min(img1.cols, img1.rows);
  const double k = o.view_scale > 0 ? std::max(o.view_scale, fit) : fit;
  const double ox = Uniform(rng, 0, std::max(0.0, img1.cols * k - s)),
               oy = Uniform(rng, 0, std::max(0.0, img1.rows * k - s));
  const Homography crop = Compose(Translation(-ox, -oy), ResizeTransform(k, k));

  // Augmentation T on the view frame: similarity about the centre, then a perspective corner jitter.
  double f = 1;
  if (o.curriculum_steps > 0)
    f = o.curriculum_start + (1 - o.curriculum_start) * std::min(1.0, static_cast<double>(step) / o.curriculum_steps);
  TransformRanges ranges;
  ranges.max_rotation_deg = o.max_rotation_deg * f;
  ranges.min_scale = 1 - (1 - o.min_scale) * f, ranges.max_scale = 1 + (o.max_scale - 1) * f;
  ranges.max_translation = o.max_translation * f;
  const double perspective = o.perspective * f;
  const cv::Size view(s, s);
  Homography t = SampleTransform(ranges, view, rng).H;
  if (perspective > 0) {
    std::vector<cv::Point2f> src{{0, 0}, {float(s), 0}, {float(s), float(s)}, {0, float(s)}}, dst;
    for (const auto& p : src)
      dst.emplace_back(p.x + float(Uniform(rng, -perspective, perspective) * s),
                       p.y + float(Uniform(rng, -perspective, perspective) * s));
    t = Compose(cv::Matx33d(cv::getPerspectiveTransform(src, dst)), t);
  }

  TrainSample out;
  out.name = simulated ? pair.name + "+sim" : pair.name;
  const Homography w0 = Normalize(Compose(t, Compose(crop, h)));
  const Homography w1 = crop;
  cv::warpPerspective(img0, out.image0, cv::Mat(w0), view, cv::INTER_LINEAR, cv::BORDER_CONSTANT, 0);
  cv::warpPerspective(img1, out.image1, cv::Mat(w1), view, cv::INTER_LINEAR, cv::BORDER_CONSTANT, 0);
  out.H_1_from_0 = Invert(t);
  Photometric(out.image0, o, rng);
  Photometric(out.image1, o, rng);
  return out;
}

TrainBatch TrainData::MakeBatch(int64_t step, int batch_size) const {
  TrainBatch batch;
  for (int i = 0; i < batch_size; ++i) batch.push_back(MakeSample(step, i));
  return batch;
}

BatchQueue::BatchQueue(const TrainData& data, int batch_size, int64_t first_step)
    : data_(data), batch_size_(batch_size), next_to_make_(first_step), next_to_take_(first_step) {
  for (int i = 0; i < data.options().workers; ++i) threads_.emplace_back([this] { Work(); });
}

BatchQueue::~BatchQueue() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  changed_.notify_all();
  for (auto& t : threads_) t.join();
}

void BatchQueue::Work() {
  const int64_t ahead = data_.options().queue;
  while (true) {
    int64_t step;
    {
      std::unique_lock<std::mutex> lock(mutex_);
      changed_.wait(lock, [&] { return stop_ || next_to_make_ < next_to_take_ + ahead; });
      if (stop_) return;
      step = next_to_make_++;
    }
    TrainBatch batch;
    std::string error;
    try {
      for (int i = 0; i < batch_size_; ++i) {
        if (stop_) return;  // the consumer is gone: a batch of large images takes seconds
        batch.push_back(data_.MakeSample(step, i));
      }
    } catch (const std::exception& e) {
      error = e.what();
    }
    {
      std::lock_guard<std::mutex> lock(mutex_);
      if (!error.empty() && error_.empty()) error_ = error;
      ready_[step] = std::move(batch);
    }
    changed_.notify_all();
  }
}

TrainBatch BatchQueue::Next(const std::function<bool()>& stopped) {
  std::unique_lock<std::mutex> lock(mutex_);
  const auto ready = [&] { return !error_.empty() || ready_.count(next_to_take_) > 0; };
  while (!ready()) {
    if (stopped && stopped()) return {};
    changed_.wait_for(lock, std::chrono::milliseconds(50));
  }
  Require(error_.empty(), "train data: ", error_);
  TrainBatch batch = std::move(ready_[next_to_take_]);
  ready_.erase(next_to_take_++);
  lock.unlock();
  changed_.notify_all();
  return batch;
}

}  // namespace mapglue
