// Tests of the dataset readers: counts and order on the real datasets, the ground-truth
// conventions checked on real pairs by image correlation, and every layout and error on
// synthetic folders.
#include "mapglue/data/dataset.h"

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "mapglue/core/error.h"
#include "test_util.h"

namespace mapglue {
namespace {

namespace fs = std::filesystem;

// ---------------------------------------------------------------------------------------------
// Helpers

// Normalised cross-correlation of Sobel gradient magnitudes between `reference` and `source`
// warped by `h_ref_from_src`, over the pixels the warp covers (eroded, so that the border of the
// warped image does not count as an edge). Gradients make it work across modalities.
double WarpedGradientCorrelation(const cv::Mat& source, const cv::Mat& reference,
                                 const Homography& h_ref_from_src) {
  auto gradient = [](const cv::Mat& gray) {
    cv::Mat f, gx, gy, mag;
    gray.convertTo(f, CV_32F);
    cv::Sobel(f, gx, CV_32F, 1, 0);
    cv::Sobel(f, gy, CV_32F, 0, 1);
    cv::magnitude(gx, gy, mag);
    return mag;
  };
  cv::Mat warped, coverage;
  cv::warpPerspective(source, warped, cv::Mat(h_ref_from_src), reference.size(), cv::INTER_LINEAR);
  cv::warpPerspective(cv::Mat(source.size(), CV_8U, cv::Scalar(255)), coverage, cv::Mat(h_ref_from_src),
                      reference.size(), cv::INTER_NEAREST);
  cv::erode(coverage, coverage, cv::Mat(), cv::Point(-1, -1), 3);
  const cv::Mat a = gradient(warped), b = gradient(reference);
  cv::Scalar mean_a, std_a, mean_b, std_b;
  cv::meanStdDev(a, mean_a, std_a, coverage);
  cv::meanStdDev(b, mean_b, std_b, coverage);
  cv::Mat prod;
  cv::multiply(a - mean_a[0], b - mean_b[0], prod);
  const double cov = cv::mean(prod, coverage)[0];
  return cov / (std_a[0] * std_b[0] + 1e-12);
}

cv::Mat ReadGray(const std::string& path) {
  cv::Mat img = cv::imread(path, cv::IMREAD_GRAYSCALE);
  EXPECT_FALSE(img.empty()) << "cannot read " << path;
  return img;
}

const ImagePair& FindPair(const Dataset& ds, const std::string& name) {
  for (const auto& p : ds.pairs)
    if (p.name == name) return p;
  throw std::runtime_error("no pair " + name);
}

// The correlation with the ground truth, checked to beat the ground truth shifted (in the
// reference image) by `shift` px in each of the four directions; returns it.
double ExpectBeatsShifted(const ImagePair& pair, const Homography& h, double shift) {
  const cv::Mat src = ReadGray(pair.path0), ref = ReadGray(pair.path1);
  const double best = WarpedGradientCorrelation(src, ref, h);
  const double dirs[4][2] = {{1, 0}, {-1, 0}, {0, 1}, {0, -1}};
  for (const auto& d : dirs) {
    const double shifted =
        WarpedGradientCorrelation(src, ref, Compose(Translation(shift * d[0], shift * d[1]), h));
    EXPECT_GT(best, shifted + 0.01) << pair.name << " shift (" << shift * d[0] << ", " << shift * d[1] << ")";
    std::cout << "  " << pair.name << ": ncc " << best << " vs shifted (" << shift * d[0] << ", "
              << shift * d[1] << ") " << shifted << "\n";
  }
  return best;
}

void WriteText(const fs::path& path, const std::string& text) {
  fs::create_directories(path.parent_path());
  std::ofstream(path) << text;
}

// The readers never decode images, so an empty file stands in for one.
void Touch(const fs::path& path) { WriteText(path, ""); }

std::string OpenError(const std::string& spec) {
  try {
    OpenDataset(spec);
  } catch (const Error& e) {
    return e.what();
  }
  ADD_FAILURE() << "no error for " << spec;
  return "";
}

std::string SelectError(const Dataset& ds, const std::string& ranges) {
  try {
    SelectPairs(ds, ranges);
  } catch (const Error& e) {
    return e.what();
  }
  ADD_FAILURE() << "no error for " << ranges;
  return "";
}

#define EXPECT_HAS(text, part) EXPECT_NE(std::string(text).find(part), std::string::npos) << (text)

void ExpectNear(const Homography& a, const Homography& b, double tol = 1e-9) {
  for (int i = 0; i < 9; ++i) EXPECT_NEAR(a.val[i], b.val[i], tol) << "entry " << i;
}

// ---------------------------------------------------------------------------------------------
// Real datasets: counts and order

TEST(DatasetReal, SrifOpticalMapHas150PairsInNumericOrder) {
  MAPGLUE_REQUIRE_SHARED(dir, "srif/Optical-Map");
  const Dataset ds = OpenDataset("srif:" + dir);
  EXPECT_EQ(ds.kind, "srif");
  ASSERT_EQ(ds.pairs.size(), 150u);
  for (size_t i = 0; i < ds.pairs.size(); ++i) {
    const std::string n = std::to_string(i + 1);
    EXPECT_EQ(ds.pairs[i].name, "Optical-Map/pair" + n);
    EXPECT_EQ(fs::path(ds.pairs[i].path0).filename(), "pair" + n + "_1.jpg");
    EXPECT_EQ(fs::path(ds.pairs[i].path1).filename(), "pair" + n + "_2.jpg");
  }
  // Optical-Map is aligned: identity stays identity in 0-based pixels.
  ExpectNear(ds.pairs[4].H_1_from_0, Homography::eye());
}

TEST(DatasetReal, NirvisRootHas72PairsSceneBySceneInNumericOrder) {
  MAPGLUE_REQUIRE_SHARED(dir, "nir-vis-rs");
  const Dataset ds = OpenDataset("nirvis:" + dir);
  ASSERT_EQ(ds.pairs.size(), 72u);
  EXPECT_EQ(ds.pairs[0].name, "Aerial/pair1");
  EXPECT_EQ(ds.pairs[1].name, "Aerial/pair2");
  EXPECT_EQ(ds.pairs.back().name.rfind("Mountain/", 0), 0u);
  EXPECT_EQ(fs::path(ds.pairs[0].path0).filename(), "VIS_1.jpg");
  EXPECT_EQ(fs::path(ds.pairs[0].path1).filename(), "NIR_TF_1.jpg");
  // One scene folder alone works too.
  EXPECT_EQ(OpenDataset("nirvis:" + dir + "/City").pairs.size(), 8u);
}

TEST(DatasetReal, Suffix3mosHas192Pairs) {
  MAPGLUE_REQUIRE_SHARED(dir, "3mos");
  const Dataset ds = OpenDataset("suffix:" + dir + ",_optical,_sar");
  ASSERT_EQ(ds.pairs.size(), 192u);
  EXPECT_EQ(ds.pairs[0].name, "ALOS_desert_0");
  EXPECT_EQ(fs::path(ds.pairs[0].path1).filename(), "ALOS_desert_0_sar.jpg");
  ExpectNear(ds.pairs[0].H_1_from_0, Homography::eye());
}

TEST(DatasetReal, AlignedRoadsceneHas180Pairs) {
  MAPGLUE_REQUIRE_SHARED(dir, "roadscene");
  const Dataset ds = OpenDataset("aligned:" + dir + "/visible," + dir + "/infrared");
  ASSERT_EQ(ds.pairs.size(), 180u);
  EXPECT_EQ(fs::path(ds.pairs[0].path0).filename(), fs::path(ds.pairs[0].path1).filename());
  EXPECT_HAS(ds.pairs[0].path1, "infrared");
}

// ---------------------------------------------------------------------------------------------
// Conventions, each checked on real pairs

// NIR-VIS-RS: GT maps VIS to NIR_TF in 0-based pixels. One pair per scene.
TEST(DatasetConvention, NirvisGroundTruthMapsVisToNir) {
  MAPGLUE_REQUIRE_SHARED(dir, "nir-vis-rs");
  const Dataset ds = OpenDataset("nirvis:" + dir);
  for (const char* name : {"Aerial/pair1", "City/pair1", "Coast/pair1", "Desert/pair1", "Mountain/pair1"}) {
    const ImagePair& pair = FindPair(ds, name);
    ExpectBeatsShifted(pair, pair.H_1_from_0, 3.0);
    // The inverse direction would be wrong: check that it really is worse.
    const cv::Mat src = ReadGray(pair.path0), ref = ReadGray(pair.path1);
    EXPECT_GT(WarpedGradientCorrelation(src, ref, pair.H_1_from_0),
              WarpedGradientCorrelation(src, ref, Invert(pair.H_1_from_0)) + 0.01)
        << name;
  }
}

// SRIF: which origin do the stored 2x3 affines use? Reading the file's H with origin offset o gives
// H0 x = H (x + o) - o, which differs between conventions by A (o, o) - (o, o), A the linear part:
// about 2 px between o = 1 and o = 0 for the 90-degree rotations of Optical-Depth pairs 2, 6, 31
// and 95, well under a pixel for small rotations, where the images cannot tell them apart.
// Measured (gradient NCC, 0.25 px search): on Optical-Depth the best alignment lies halfway
// between o = 0 and o = 1 on every pair tried (0.42-0.56 of the way for pairs 2, 4, 6, 10, 15, 16,
// 25, 31, 95): the files use pixel-corner coordinates (o = 0.5), which the reader therefore uses.
// Optical-Optical and Optical-Infrared correlate too weakly to resolve a pixel.
TEST(DatasetConvention, SrifGroundTruthIsPixelCornerBased) {
  // The reader takes SRIF's affine in pixel-corner coordinates (T = translate(0.5, 0.5)). On rotated
  // pairs the 1-based reading (T = translate(1, 1)) and the raw matrix taken as 0-based differ from
  // it by more than a pixel; the images must prefer the reader's choice.
  MAPGLUE_REQUIRE_SHARED(dir, "srif/Optical-Depth");
  const Dataset ds = OpenDataset("srif:" + dir);
  const Homography th = Translation(0.5, 0.5);
  for (const char* name :
       {"Optical-Depth/pair2", "Optical-Depth/pair6", "Optical-Depth/pair31", "Optical-Depth/pair95"}) {
    const ImagePair& pair = FindPair(ds, name);
    ExpectBeatsShifted(pair, pair.H_1_from_0, 3.0);
    // Back to the matrix stored in the file, and its 1-based conversion.
    const Homography raw = Normalize(th * pair.H_1_from_0 * Invert(th));
    ExpectNear(FromPixelCorners(raw), pair.H_1_from_0, 1e-9);
    const Homography one_based = FromOneBased(raw);
    const cv::Point2d d = Project(raw, {0, 0}) - Project(one_based, {0, 0});
    ASSERT_GT(std::hypot(d.x, d.y), 1.4) << name << ": pick a pair where the conventions differ";
    const cv::Mat src = ReadGray(pair.path0), ref = ReadGray(pair.path1);
    const double ncc_one = WarpedGradientCorrelation(src, ref, one_based);
    const double ncc_raw = WarpedGradientCorrelation(src, ref, raw);
    const double ncc_half = WarpedGradientCorrelation(src, ref, pair.H_1_from_0);
    std::cout << "  " << name << " (1-based and raw " << std::hypot(d.x, d.y) << " px apart): ncc 1-based "
              << ncc_one << ", raw " << ncc_raw << ", pixel-corner " << ncc_half << "\n";
    EXPECT_GT(ncc_half, ncc_one + 0.01) << name;
    EXPECT_GT(ncc_half, ncc_raw + 0.01) << name;
  }
}

// The algebra of FromOneBased, for what the images cannot resolve.
TEST(DatasetConvention, FromOneBasedAlgebra) {
  ExpectNear(FromOneBased(Translation(3, -2)), Translation(3, -2));
  // A scale s about the 1-based origin maps 1-based pixel 1 (0-based 0) to s, i.e. 0-based s - 1.
  const Homography s = {2, 0, 0, 0, 3, 0, 0, 0, 1};
  const cv::Point2d p = Project(FromOneBased(s), {0, 0});
  EXPECT_NEAR(p.x, 1.0, 1e-12);
  EXPECT_NEAR(p.y, 2.0, 1e-12);
}

// ---------------------------------------------------------------------------------------------
// Synthetic layouts

TEST(DatasetSrif, NumericOrderConversionAndErrors) {
  const fs::path dir = test::TempDir("srif_synth") + "/Group";
  for (int i : {10, 2, 1}) {
    Touch(dir / ("pair" + std::to_string(i) + "_1.jpg"));
    Touch(dir / ("pair" + std::to_string(i) + "_2.jpg"));
    WriteText(dir / ("gt_" + std::to_string(i) + ".txt"), "1 0 5\n0 1 -3\n");
  }
  WriteText(dir / "gt_2.txt", "2 0 0\n0 2 0\n");  // scale 2 about the top-left image corner
  const Dataset ds = OpenDataset("srif:" + dir.string());
  ASSERT_EQ(ds.pairs.size(), 3u);
  EXPECT_EQ(ds.pairs[0].name, "Group/pair1");
  EXPECT_EQ(ds.pairs[1].name, "Group/pair2");
  EXPECT_EQ(ds.pairs[2].name, "Group/pair10");
  ExpectNear(ds.pairs[0].H_1_from_0, Translation(5, -3));
  ExpectNear(ds.pairs[1].H_1_from_0, Homography(2, 0, 0.5, 0, 2, 0.5, 0, 0, 1));

  WriteText(dir / "gt_2.txt", "1 0\n0 1\n");
  std::string e = OpenError("srif:" + dir.string());
  EXPECT_HAS(e, "gt_2.txt");
  EXPECT_HAS(e, "expected 6 numbers, found 4");
  WriteText(dir / "gt_2.txt", "1 0 0\n0 1 x\n");
  EXPECT_HAS(OpenError("srif:" + dir.string()), "('x') is not a number");
  WriteText(dir / "gt_2.txt", "1 2 0\n2 4 0\n");
  e = OpenError("srif:" + dir.string());
  EXPECT_HAS(e, "gt_2.txt");
  EXPECT_HAS(e, "singular");
  WriteText(dir / "gt_2.txt", "1 0 nan\n0 1 0\n");
  EXPECT_HAS(OpenError("srif:" + dir.string()), "non-finite");
  fs::remove(dir / "gt_2.txt");
  e = OpenError("srif:" + dir.string());
  EXPECT_HAS(e, "gt_2.txt");
  EXPECT_HAS(e, "missing");
  WriteText(dir / "gt_2.txt", "1 0 0\n0 1 0\n");
  fs::remove(dir / "pair10_2.jpg");
  EXPECT_HAS(OpenError("srif:" + dir.string()), "pair10_2.<image> is missing");
}

TEST(DatasetNirvis, MissingPartnerIsNamed) {
  const fs::path dir = test::TempDir("nirvis_synth") + "/Scene";
  Touch(dir / "VIS_1.jpg");
  Touch(dir / "NIR_TF_1.jpg");
  WriteText(dir / "GT_1.txt", "1 0 2\n0 1 3\n0 0 1\n");
  Touch(dir / "VIS_2.jpg");
  WriteText(dir / "GT_2.txt", "1 0 2\n0 1 3\n0 0 1\n");
  const std::string e = OpenError("nirvis:" + dir.string());
  EXPECT_HAS(e, "NIR_TF_2.<image> is missing");
  Touch(dir / "NIR_TF_2.png");
  const Dataset ds = OpenDataset("nirvis:" + dir.parent_path().string());
  ASSERT_EQ(ds.pairs.size(), 2u);
  ExpectNear(ds.pairs[1].H_1_from_0, Translation(2, 3));  // 0-based: no conversion
}

TEST(DatasetMapdata, ReadsWithAndWithoutGroundTruth) {
  const fs::path dir = test::TempDir("mapdata_synth");
  Touch(dir / "010/1/L.png");
  Touch(dir / "010/1/R.tif");
  Touch(dir / "002/10/L.JPG");
  Touch(dir / "002/10/R.jpeg");
  Touch(dir / "002/2/L.png");
  Touch(dir / "002/2/R.png");
  WriteText(dir / "002/2/H_R_from_L.txt", "1 0 4\n0 1 5\n0 0 1\n");
  Touch(dir / "002/3/notes.txt");  // no images: not a pair
  const Dataset ds = OpenDataset("mapdata:" + dir.string());
  ASSERT_EQ(ds.pairs.size(), 3u);
  EXPECT_EQ(ds.pairs[0].name, "002/2");
  EXPECT_EQ(ds.pairs[1].name, "002/10");
  EXPECT_EQ(ds.pairs[2].name, "010/1");
  ExpectNear(ds.pairs[0].H_1_from_0, Translation(4, 5));
  // No H_R_from_L.txt: the pair is aligned.
  ExpectNear(ds.pairs[1].H_1_from_0, Homography::eye());
  EXPECT_EQ(fs::path(ds.pairs[2].path1).filename(), "R.tif");

  WriteText(dir / "002/2/H_R_from_L.txt", "1 0 4\n0 1\n");
  std::string e = OpenError("mapdata:" + dir.string());
  EXPECT_HAS(e, "H_R_from_L.txt");
  EXPECT_HAS(e, "expected 9 numbers, found 5");
  WriteText(dir / "002/2/H_R_from_L.txt", "0 0 0\n0 0 0\n0 0 0\n");
  EXPECT_HAS(OpenError("mapdata:" + dir.string()), "singular");
  fs::remove(dir / "002/2/H_R_from_L.txt");
  fs::remove(dir / "010/1/R.tif");
  e = OpenError("mapdata:" + dir.string());
  EXPECT_HAS(e, "R.<image> is missing");
  EXPECT_HAS(e, "010");
  Touch(dir / "010/1/R.tif");
  Touch(dir / "010/1/R.png");
  EXPECT_HAS(OpenError("mapdata:" + dir.string()), "ambiguous");
}

TEST(DatasetAligned, SkipsUnmatchedFiles) {
  const fs::path dir = test::TempDir("aligned_synth");
  for (const char* n : {"b10.jpg", "b2.jpg", "only0.jpg", "notes.txt"}) Touch(dir / "vis" / n);
  for (const char* n : {"b10.jpg", "b2.jpg", "only1.jpg", "notes.txt"}) Touch(dir / "ir" / n);
  const Dataset ds = OpenDataset("aligned:" + (dir / "vis").string() + "," + (dir / "ir").string());
  ASSERT_EQ(ds.pairs.size(), 2u);
  EXPECT_EQ(ds.pairs[0].name, "b2.jpg");
  EXPECT_EQ(ds.pairs[1].name, "b10.jpg");
  EXPECT_EQ(ds.pairs[1].path1, (dir / "ir" / "b10.jpg").string());
  ExpectNear(ds.pairs[0].H_1_from_0, Homography::eye());

  fs::create_directories(dir / "empty");
  std::string e = OpenError("aligned:" + (dir / "vis").string() + "," + (dir / "empty").string());
  EXPECT_HAS(e, "no file name is present in both");
  e = OpenError("aligned:" + (dir / "vis").string() + "," + (dir / "nope").string());
  EXPECT_HAS(e, "nope");
  EXPECT_HAS(e, "does not exist");
  EXPECT_HAS(OpenError("aligned:" + (dir / "vis").string()), "expected aligned:DIR0,DIR1");
}

TEST(DatasetSuffix, PairsBySuffixWithDifferentExtensions) {
  const fs::path dir = test::TempDir("suffix_synth");
  Touch(dir / "s10_opt.png");
  Touch(dir / "s10_sar.tif");
  Touch(dir / "s2_opt.jpg");
  Touch(dir / "s2_sar.jpg");
  Touch(dir / "readme.txt");
  Touch(dir / "other.jpg");
  const Dataset ds = OpenDataset("suffix:" + dir.string() + ",_opt,_sar");
  ASSERT_EQ(ds.pairs.size(), 2u);
  EXPECT_EQ(ds.pairs[0].name, "s2");
  EXPECT_EQ(ds.pairs[1].name, "s10");
  EXPECT_EQ(fs::path(ds.pairs[1].path0).filename(), "s10_opt.png");
  EXPECT_EQ(fs::path(ds.pairs[1].path1).filename(), "s10_sar.tif");

  Touch(dir / "s3_opt.jpg");
  EXPECT_HAS(OpenError("suffix:" + dir.string() + ",_opt,_sar"), "s3_sar.<image> is missing");
  fs::remove(dir / "s3_opt.jpg");
  Touch(dir / "s4_sar.jpg");
  EXPECT_HAS(OpenError("suffix:" + dir.string() + ",_opt,_sar"), "s4_opt.<image> is missing");
  EXPECT_HAS(OpenError("suffix:" + dir.string() + ",_opt"), "expected suffix:DIR,SUF0,SUF1");
}

TEST(DatasetCsv, RowsWithAndWithoutGroundTruth) {
  const fs::path dir = test::TempDir("csv_synth");
  Touch(dir / "imgs/a0.png");
  Touch(dir / "imgs/a1.png");
  Touch(dir / "b0.jpg");
  const fs::path abs1 = dir / "elsewhere" / "b1.jpg";
  Touch(abs1);
  WriteText(dir / "list.csv",
            "image0,image1,h00,h01,h02,h10,h11,h12,h20,h21,h22\n"
            "# a comment\n"
            "\n"
            "imgs/a0.png, imgs/a1.png, 1,0,7, 0,1,-2, 0,0,1\n"
            "b0.jpg," +
                abs1.string() + "\n");
  const Dataset ds = OpenDataset("csv:" + (dir / "list.csv").string());
  ASSERT_EQ(ds.pairs.size(), 2u);
  EXPECT_EQ(ds.pairs[0].path0, (dir / "imgs/a0.png").string());
  ExpectNear(ds.pairs[0].H_1_from_0, Translation(7, -2));
  EXPECT_EQ(ds.pairs[1].path0, (dir / "b0.jpg").string());
  EXPECT_EQ(ds.pairs[1].path1, abs1.string());
  ExpectNear(ds.pairs[1].H_1_from_0, Homography::eye());  // no numbers: an aligned pair
}

TEST(DatasetCsv, ErrorsNameFileAndLine) {
  const fs::path dir = test::TempDir("csv_errors");
  Touch(dir / "a.png");
  Touch(dir / "b.png");
  const std::string csv = (dir / "bad.csv").string();
  WriteText(csv, "# header-less\na.png,b.png\na.png,b.png,1,2\n");
  std::string e = OpenError("csv:" + csv);
  EXPECT_HAS(e, csv + ":3");
  EXPECT_HAS(e, "expected 2 or 11 fields, found 4");
  WriteText(csv, "a.png,b.png,1,0,0,0,1,0,0,0,oops\n");
  e = OpenError("csv:" + csv);
  EXPECT_HAS(e, csv + ":1");
  EXPECT_HAS(e, "'oops'");
  WriteText(csv, "\n\na.png,missing.png\n");
  e = OpenError("csv:" + csv);
  EXPECT_HAS(e, csv + ":3");
  EXPECT_HAS(e, "missing.png");
  WriteText(csv, "a.png,b.png,0,0,0,0,0,0,0,0,0\n");
  EXPECT_HAS(OpenError("csv:" + csv), "singular");
  WriteText(csv, "image0,image1\n# nothing\n");
  EXPECT_HAS(OpenError("csv:" + csv), "no pairs found");
  EXPECT_HAS(OpenError("csv:" + (dir / "absent.csv").string()), "absent.csv");
}

TEST(DatasetSpec, BadSpecsAreErrors) {
  std::string e = OpenError("/some/folder");
  EXPECT_HAS(e, "/some/folder");
  EXPECT_HAS(e, "srif, nirvis, mapdata, aligned, suffix, csv");
  e = OpenError("hpatches:/x");
  EXPECT_HAS(e, "unknown kind 'hpatches'");
  EXPECT_HAS(e, "srif, nirvis, mapdata, aligned, suffix, csv");
  const std::string missing = test::TempDir("spec_missing") + "/absent";
  for (const char* kind : {"srif:", "nirvis:", "mapdata:"}) {
    e = OpenError(kind + missing);
    EXPECT_HAS(e, missing);
    EXPECT_HAS(e, "does not exist");
  }
  const std::string empty = test::TempDir("spec_empty");
  EXPECT_HAS(OpenError("srif:" + empty), "no pairs found");
  EXPECT_HAS(OpenError("mapdata:" + empty), "no pairs found");
}

// ---------------------------------------------------------------------------------------------
// SelectPairs

Dataset Numbered(int n) {
  Dataset ds;
  ds.kind = "csv";
  ds.root = "x";
  for (int i = 1; i <= n; ++i) {
    ImagePair p;
    p.name = std::to_string(i);
    ds.pairs.push_back(p);
  }
  return ds;
}

std::string Names(const Dataset& ds) {
  std::string s;
  for (const auto& p : ds.pairs) s += (s.empty() ? "" : " ") + p.name;
  return s;
}

TEST(DatasetSelect, Ranges) {
  const Dataset ds = Numbered(150);
  const Dataset last = SelectPairs(ds, "121-150");
  ASSERT_EQ(last.pairs.size(), 30u);
  EXPECT_EQ(last.pairs.front().name, "121");
  EXPECT_EQ(last.pairs.back().name, "150");
  EXPECT_EQ(last.kind, "csv");
  EXPECT_EQ(Names(SelectPairs(ds, "1,5,9-12")), "1 5 9 10 11 12");
  EXPECT_EQ(Names(SelectPairs(ds, " 3 , 2-4 ")), "2 3 4");  // dataset order, no duplicates
  EXPECT_EQ(Names(SelectPairs(ds, "150")), "150");
}

TEST(DatasetSelect, ErrorsSayHowManyPairs) {
  const Dataset ds = Numbered(150);
  for (const char* bad : {"0", "151", "140-151", "", "a", "1-", "-3", "5-2", "1,,2", "1-2-3", "1.5"}) {
    const std::string e = SelectError(ds, bad);
    EXPECT_HAS(e, "the dataset has 150 pairs");
  }
}

}  // namespace
}  // namespace mapglue
