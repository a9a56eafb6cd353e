// A synthetic scene's layout rendered as an electronic navigation map: flat colours, road casings.
#include <opencv2/imgproc.hpp>

#include "mapglue/data/synthetic_layout.h"

namespace mapglue::synthetic {

cv::Mat RenderMap(const Layout& layout, cv::Size size) {
  cv::Mat img(size, CV_8UC3, cv::Scalar(242, 239, 233));
  for (const auto& p : layout.patches) {
    const cv::Scalar color = p.cover == Cover::kForest  ? cv::Scalar(173, 209, 158)
                             : p.cover == Cover::kField ? cv::Scalar(212, 232, 188)
                                                        : cv::Scalar(200, 230, 190);
    Fill(img, p.outline, color);
  }
  const cv::Scalar water(170, 211, 223);
  for (const auto& l : layout.lakes) Fill(img, l, water);
  for (const auto& r : layout.rivers) Stroke(img, r.points, water, r.width);
  // Casings first, then fills, minor roads below major ones.
  for (const auto& r : layout.roads) {
    Stroke(img, r.points, r.major ? cv::Scalar(214, 172, 120) : cv::Scalar(190, 186, 180), r.width + 2);
  }
  for (int major = 0; major < 2; ++major) {
    for (const auto& r : layout.roads) {
      if (r.major == (major == 1))
        Stroke(img, r.points, major ? cv::Scalar(252, 214, 164) : cv::Scalar(255, 255, 255), r.width);
    }
  }
  for (const auto& b : layout.buildings) {
    const Polyline outline(b.corners.begin(), b.corners.end());
    Fill(img, outline, cv::Scalar(217, 208, 201));
    cv::polylines(img, std::vector<std::vector<cv::Point>>{Fixed(outline)}, true, cv::Scalar(196, 184, 175),
                  1, cv::LINE_AA, kShift);
  }
  return img;
}

}  // namespace mapglue::synthetic
