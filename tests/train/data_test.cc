// TrainData's per-pair ground-truth correction (DataSource::correct_shift): pairs whose image1 is
// image0 moved by a known shift, under an identity ground truth, come out with that shift in their
// ground truth; the option is checked.
#include "mapglue/train/data.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <opencv2/imgproc.hpp>
#include <string>

#include "mapglue/align/refine_homography.h"
#include "mapglue/core/error.h"
#include "mapglue/data/synthetic.h"
#include "mapglue/io/image.h"
#include "test_util.h"

namespace fs = std::filesystem;

namespace mapglue {
namespace {

// Three aligned pairs (image0 a generated aerial image, image1 its map moved 3 px down and 1 px
// left), as a source spec.
std::string ShiftedSource() {
  const std::string dir = test::TempDir("shifted_source");
  WriteSceneSet(dir, 3, 40, cv::Size(256, 224));
  for (const auto& entry : fs::directory_iterator(fs::path(dir) / "map")) {
    const cv::Mat map = LoadImage(entry.path().string()).rgb;
    cv::Mat moved;
    cv::warpAffine(map, moved, cv::Matx23d(1, 0, -1, 0, 1, 3), map.size(), cv::INTER_LINEAR, cv::BORDER_REPLICATE);
    SaveImage(entry.path().string(), moved);
  }
  return "aligned:" + dir + "/aerial," + dir + "/map";
}

TEST(TrainData, CorrectShiftMovesEachGroundTruthToTheImagesAlignment) {
  DataOptions o;
  o.sources = {{ShiftedSource(), 1, "1-3"}};
  o.workers = 1;
  const TrainData plain(o, 1);
  EXPECT_TRUE(plain.shifts(0).empty());
  o.sources[0].correct_shift = 6;
  const TrainData corrected(o, 1);
  ASSERT_EQ(corrected.shifts(0).size(), 3u);
  for (const cv::Point2d& t : corrected.shifts(0)) {
    // The aerial rendering's structure optimum sits up to ~1 px from its map (align_test.cc).
    EXPECT_NEAR(t.x, -1, 1.0);
    EXPECT_NEAR(t.y, 3, 1.0);
  }
  // The views follow it: view 0 is image0 warped by the pair's ground truth into view 1's frame
  // (train/data.h), so with no augmentation the corrected views are aligned and the plain ones are
  // the shift apart (scaled by the crop's 256 / 224).
  o.max_rotation_deg = 0, o.perspective = 0, o.max_translation = 0, o.min_scale = o.max_scale = 1;
  o.brightness = o.contrast = o.gamma = o.noise = o.blur_probability = 0;
  o.swap_probability = 0;
  o.size = 256;  // the shorter side is scaled to fit the view: 224 -> 256 px
  const auto residual = [&](int correct_shift) {
    o.sources[0].correct_shift = correct_shift;
    const TrainSample s = TrainData(o, 1).MakeSample(0, 0);
    cv::Mat v0, v1;
    s.image0.convertTo(v0, CV_8U, 255), s.image1.convertTo(v1, CV_8U, 255);
    return BestShift(v0, v1, s.H_1_from_0, 6);
  };
  const cv::Point2d aligned = residual(6), apart = residual(0);
  EXPECT_LT(std::hypot(aligned.x, aligned.y), 1.0);
  EXPECT_NEAR(apart.y, 3 * 256.0 / 224, 1.0);
  o.sources[0].correct_shift = -1;
  EXPECT_THROW(TrainData(o, 1), Error);
}

}  // namespace
}  // namespace mapglue
