// Training pairs (paper section V.A): datasets mixed by weight, random perspective/similarity
// augmentation, photometric changes, square crops; prepared by worker threads ahead of the network.
// Torch-free. Every sample is a pure function of (seed, step, index in the batch), so a resumed run
// sees exactly the data an uninterrupted one would.
#pragma once

#include <atomic>
#include <condition_variable>
#include <functional>
#include <cstdint>
#include <map>
#include <mutex>
#include <opencv2/core.hpp>
#include <string>
#include <thread>
#include <vector>

#include "mapglue/data/dataset.h"
#include "mapglue/geometry/homography.h"

namespace mapglue {

struct DataSource {
  std::string spec;   // a dataset spec of OpenDataset (srif:DIR, nirvis:DIR, mapdata:DIR, aligned:, suffix:, csv:)
  double weight = 1;  // relative probability of drawing a pair from it
  std::string pairs;  // 1-based positions (SelectPairs); "" = the train split: the first 80 % of the pairs
  // Probability, in [0, 1], that a sample of this source is a simulated cross-modal pair
  // (train/modality.h): both views then come from the pair's image0, read in colour, so their ground
  // truth is the identity (exact); one view, drawn as swap_probability decides, is image0's gray and
  // the other a random SimulateModality rendering of it. The sample's name ends in "+sim". Meant for
  // sources whose image0 is optical; image1 is not read for such a sample.
  double simulate = 0;
  // When > 0, each pair's ground truth is moved, once as the data opens, by the translation of
  // image1 within +-correct_shift px that aligns the two images' structure best (BestShift,
  // align/refine_homography.h): for sources whose ground truth is off by a few pixels (SRIF
  // Optical-Map, about 2 px vertically). A pair whose best shift lies on the search's edge keeps its
  // ground truth (its shift counts as 0). For training only; the benchmark keeps the dataset's. 0: off.
  int correct_shift = 0;
  // The JSON key of every field (core/config_json.h).
  template <class Self, class Visit>
  static void Fields(Self& self, Visit&& visit) {
    visit("spec", self.spec);
    visit("weight", self.weight);
    visit("pairs", self.pairs);
    visit("simulate", self.simulate);
    visit("correct_shift", self.correct_shift);
  }
};

struct DataOptions {
  // No default: where the data lies is the application's choice (the CLI's is ../shared/data). A
  // TrainData needs at least one.
  std::vector<DataSource> sources;
  int size = 512;  // training images are size x size (paper: 512)
  // Scale applied to view 1 before its square crop: 0 = its shorter side becomes `size` (the whole
  // image, at whatever scale that takes); > 0 = a fixed factor, e.g. 1 to train at the native
  // resolution that evaluation uses (images smaller than `size` at that scale are enlarged to fit).
  double view_scale = 0;
  // Geometric augmentation of view 0 (see MakeSample): similarity about the centre, then a perspective
  // jitter moving each corner by up to `perspective` of the size.
  double max_rotation_deg = 180;  // rotation U(-180, 180)
  double min_scale = 0.5, max_scale = 1.5;
  double max_translation = 0.5;  // |t| U(0, 0.5) of the size, random direction per axis
  double perspective = 0.1;
  // Curriculum: the geometric ranges above are scaled by f = start + (1 - start) min(1, step /
  // curriculum_steps) (rotation, translation and perspective by f; scales by 1 +- f times their
  // deviation from 1), so descriptors learnt from scratch see mild transforms first. 0 steps: off.
  int curriculum_steps = 0;
  double curriculum_start = 0.05;
  double swap_probability = 0.5;  // exchange the two modalities of a pair (both directions get trained)
  // Photometric changes, drawn independently for each view.
  double brightness = 0.15;       // added, U(-b, b) on [0, 1] intensities
  double contrast = 0.3;          // factor U(1 - c, 1 + c) about 0.5
  double gamma = 0.4;             // exponent exp(U(-g, g))
  double noise = 0.03;            // Gaussian noise, sigma U(0, noise)
  double blur_probability = 0.3;  // Gaussian blur with sigma U(0.3, max_blur_sigma)
  double max_blur_sigma = 1.5;
  int workers = 2;  // threads preparing batches
  int queue = 3;    // batches prepared ahead
  void Check() const;
  // The JSON key of every field (core/config_json.h; TrainConfig's key "data").
  template <class Self, class Visit>
  static void Fields(Self& self, Visit&& visit) {
    visit("sources", self.sources);
    visit("size", self.size);
    visit("view_scale", self.view_scale);
    visit("max_rotation_deg", self.max_rotation_deg);
    visit("min_scale", self.min_scale);
    visit("max_scale", self.max_scale);
    visit("max_translation", self.max_translation);
    visit("perspective", self.perspective);
    visit("curriculum_steps", self.curriculum_steps);
    visit("curriculum_start", self.curriculum_start);
    visit("swap_probability", self.swap_probability);
    visit("brightness", self.brightness);
    visit("contrast", self.contrast);
    visit("gamma", self.gamma);
    visit("noise", self.noise);
    visit("blur_probability", self.blur_probability);
    visit("max_blur_sigma", self.max_blur_sigma);
    visit("workers", self.workers);
    visit("queue", self.queue);
  }
};

// One training pair: two gray views (CV_32FC1 in [0, 1], size x size) and the ground truth.
struct TrainSample {
  cv::Mat image0, image1;
  Homography H_1_from_0 = Homography::eye();  // 0-based pixels of the views
  std::string name;                           // source pair, e.g. "Optical-Map/pair5" ("...+sim": simulated)
};
using TrainBatch = std::vector<TrainSample>;

class TrainData {
 public:
  // Opens every source (throws Error naming a bad spec or an empty selection).
  TrainData(const DataOptions& options, uint64_t seed);
  const DataOptions& options() const { return options_; }
  size_t pairs() const;  // pairs over all sources
  // The shifts that correct_shift moved each pair of source `source` by (empty when it is off).
  const std::vector<cv::Point2d>& shifts(size_t source) const { return shifts_.at(source); }

  // Sample `index` of the batch of `step`: the source is drawn by weight, the pair uniformly, and
  // whether it is simulated by the source's `simulate` (then image0 and image1 below are image0's
  // gray and its rendering, in either order, and H_1_from_0 of the pair is the identity).
  // view1 = image1 scaled (view_scale) and randomly cropped to size x size (crop C);
  // view0 = image0 warped by T * C * H_1_from_0, with T the random augmentation (so view0 is view1's
  // frame transformed by T); the ground truth of the views is therefore H_1_from_0 = T^-1.
  TrainSample MakeSample(int64_t step, int index) const;
  TrainBatch MakeBatch(int64_t step, int batch_size) const;

 private:
  DataOptions options_;
  uint64_t seed_;
  std::vector<Dataset> datasets_;
  std::vector<double> weights_;
  std::vector<double> simulate_;  // DataSource::simulate of each source
  std::vector<std::vector<cv::Point2d>> shifts_;  // per source and pair, see shifts()
};

// Batches of steps first_step, first_step + 1, ... prepared by options.workers threads, at most
// options.queue ahead of the consumer. Next() returns them in step order.
class BatchQueue {
 public:
  BatchQueue(const TrainData& data, int batch_size, int64_t first_step);
  ~BatchQueue();
  BatchQueue(const BatchQueue&) = delete;
  BatchQueue& operator=(const BatchQueue&) = delete;
  // The next batch; an empty one when `stopped` (polled while waiting) becomes true first.
  TrainBatch Next(const std::function<bool()>& stopped = nullptr);

 private:
  void Work();
  const TrainData& data_;
  int batch_size_;
  std::mutex mutex_;
  std::condition_variable changed_;
  int64_t next_to_make_, next_to_take_;
  std::map<int64_t, TrainBatch> ready_;
  std::string error_;
  std::atomic<bool> stop_{false};  // read by the workers between samples
  std::vector<std::thread> threads_;
};

}  // namespace mapglue
