// The model in weights/: it loads as the default, and on held-out real pairs it beats SIFT where
// the model card says it does (a regression guard on the shipped weights, not a benchmark).
#include <gtest/gtest.h>

#include "mapglue/data/dataset.h"
#include "mapglue/eval/benchmark.h"
#include "mapglue/pipeline/method.h"
#include "mapglue/pipeline/model.h"
#include "test_util.h"

namespace mapglue {
namespace {

#define REQUIRE_SHIPPED_MODEL()                                                      \
  if (DefaultModelPath("fastmapglue").empty())                                       \
  GTEST_SKIP() << "weights/fastmapglue.safetensors is not installed; skipped"

// Easy AUC@{3,5,10} of `method` on SRIF Optical-Map pairs 121-130 (held out from training), one
// transform per pair.
std::vector<double> EasyAuc(const std::string& dir, const std::string& method_name) {
  const std::string spec = "srif:" + dir;
  const Dataset d = SelectPairs(OpenDataset(spec), "121-130");
  EvalOptions o;
  o.difficulties = {Difficulty::kEasy};
  o.repeats = 1;
  o.progress = false;
  auto method = MakeMethod(method_name);
  return RunBenchmark(d, spec, *method, o).summary.at(0).auc;
}

TEST(ShippedModel, IsTheDefaultAndNamesItsConfig) {
  REQUIRE_SHIPPED_MODEL();
  auto method = MakeMethod("fastmapglue");
  EXPECT_EQ(method->name(), "fastmapglue");
}

TEST(ShippedModel, BeatsSiftOnHeldOutOpticalMapPairs) {
  REQUIRE_SHIPPED_MODEL();
  MAPGLUE_REQUIRE_SHARED(dir, "srif/Optical-Map");
  const std::vector<double> model = EasyAuc(dir, "fastmapglue"), sift = EasyAuc(dir, "sift");
  ASSERT_EQ(model.size(), 3u);
  // SIFT scores 0 on this group. The shipped model scored about 40 / 15 (AUC@10 / @5) on these
  // ten pairs when it was trained; weights/fastmapglue.md has the full table.
  EXPECT_GT(model[2], sift[2] + 20) << "AUC@10 model " << model[2] << " vs SIFT " << sift[2];
  EXPECT_GT(model[1], sift[1] + 5) << "AUC@5 model " << model[1] << " vs SIFT " << sift[1];
}

}  // namespace
}  // namespace mapglue
