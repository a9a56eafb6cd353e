#include "mapglue/features/classical.h"

#include <gtest/gtest.h>

#include <opencv2/imgproc.hpp>

#include "mapglue/core/error.h"
#include "mapglue/data/synthetic.h"

namespace mapglue {
namespace {

Image SceneImage() {
  SceneOptions o;
  o.size = {320, 240};
  return ImageFromRgb(GenerateScene(o).aerial);
}

TEST(Classical, EachKindRespectsTheBudgetAndDescriptorType) {
  const Image image = SceneImage();
  struct Case {
    ClassicalKind kind;
    int type, cols;
  };
  for (const Case& c : {Case{ClassicalKind::kSift, CV_32F, 128}, Case{ClassicalKind::kOrb, CV_8U, 32},
                        Case{ClassicalKind::kAkaze, CV_8U, 61}}) {
    ClassicalOptions o;
    o.kind = c.kind;
    o.max_keypoints = 150;
    auto extractor = MakeClassicalExtractor(o);
    const Features f = extractor->Extract(image);
    EXPECT_GT(f.size(), 20u) << extractor->Name();
    EXPECT_LE(f.size(), 150u) << extractor->Name();
    EXPECT_EQ(f.scores.size(), f.size());
    EXPECT_EQ(f.descriptors.rows, static_cast<int>(f.size()));
    EXPECT_EQ(f.descriptors.type(), c.type);
    EXPECT_EQ(f.descriptors.cols, c.cols);
    EXPECT_EQ(f.image_size, image.size());
    for (const auto& p : f.keypoints) {
      EXPECT_GE(p.x, 0);
      EXPECT_LT(p.x, image.width());
    }
  }
}

TEST(Classical, FlatImageGivesNoKeypointsAndAValidEmptyDescriptorMatrix) {
  const Image flat = ImageFromRgb(cv::Mat(64, 64, CV_8UC3, cv::Scalar(90, 90, 90)));
  auto extractor = MakeClassicalExtractor({});
  const Features f = extractor->Extract(flat);
  EXPECT_EQ(f.size(), 0u);
  EXPECT_EQ(f.descriptors.rows, 0);
  EXPECT_EQ(f.descriptors.cols, 128);
}

TEST(Classical, OptionsAreChecked) {
  ClassicalOptions o;
  o.max_keypoints = 0;
  EXPECT_THROW(o.Check(), Error);
  EXPECT_THROW(MakeClassicalExtractor(o), Error);
}

}  // namespace
}  // namespace mapglue
