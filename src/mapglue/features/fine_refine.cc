#include <torch/torch.h>

#include "mapglue/features/fine_refine.h"

#include "mapglue/core/error.h"
#include "mapglue/features/superpoint.h"

namespace mapglue {

namespace {
// A features' fine map as [C, H, W] (no copy).
torch::Tensor FineMap(const Features& f) {
  Require(f.fine.type() == CV_32F && f.fine.isContinuous() &&
              f.fine.cols == f.fine_size.width * f.fine_size.height,
          "RefineMatchesFine: a fine map that does not match its size");
  return torch::from_blob(const_cast<float*>(f.fine.ptr<float>()), {f.fine.rows, f.fine_size.height, f.fine_size.width},
                          torch::kFloat32);
}
// Image points of `f` in the network's pixels (the extractor's conversion undone).
torch::Tensor NetworkPoints(const Features& f, const std::vector<cv::Point2f>& points) {
  torch::Tensor out = torch::empty({static_cast<int64_t>(points.size()), 2});
  auto a = out.accessor<float, 2>();
  for (size_t i = 0; i < points.size(); ++i) {
    a[static_cast<int64_t>(i)][0] = static_cast<float>((points[i].x + 0.5) * f.dense_scale.x - 0.5);
    a[static_cast<int64_t>(i)][1] = static_cast<float>((points[i].y + 0.5) * f.dense_scale.y - 0.5);
  }
  return out;
}
}  // namespace

bool RefineMatchesFine(const Features& features0, const Features& features1, const std::vector<cv::Point2f>& points0,
                       std::vector<cv::Point2f>* points1) {
  if (features0.fine.empty() || features1.fine.empty() || points0.empty()) return false;
  Require(points1->size() == points0.size(), "RefineMatchesFine: one point in image1 per point in image0 expected");
  Require(features0.fine.rows == features1.fine.rows, "RefineMatchesFine: fine maps of different depths");
  torch::NoGradGuard no_grad;
  const torch::Tensor kp0 = NetworkPoints(features0, points0), kp1 = NetworkPoints(features1, *points1);
  const torch::Tensor moved =
      torch::round(kp1) + WindowCorrelation(FineAt(FineMap(features0), kp0), FineMap(features1), kp1,
                                            FineNetImpl::kRadius, features1.fine_temperature);
  const auto m = moved.accessor<float, 2>();
  for (size_t i = 0; i < points1->size(); ++i) {
    (*points1)[i].x = static_cast<float>((m[static_cast<int64_t>(i)][0] + 0.5) / features1.dense_scale.x - 0.5);
    (*points1)[i].y = static_cast<float>((m[static_cast<int64_t>(i)][1] + 0.5) / features1.dense_scale.y - 0.5);
  }
  return true;
}

bool RefineMatchesFineBothWays(const Features& features0, const Features& features1,
                               std::vector<cv::Point2f>* points0, std::vector<cv::Point2f>* points1) {
  std::vector<cv::Point2f> moved1 = *points1, moved0 = *points0;
  if (!RefineMatchesFine(features0, features1, *points0, &moved1)) return false;
  RefineMatchesFine(features1, features0, *points1, &moved0);
  for (size_t i = 0; i < points0->size(); ++i) {
    (*points0)[i] = 0.5f * ((*points0)[i] + moved0[i]);
    (*points1)[i] = 0.5f * ((*points1)[i] + moved1[i]);
  }
  return true;
}

}  // namespace mapglue
