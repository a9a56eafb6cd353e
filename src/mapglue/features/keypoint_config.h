// The parameters of SuperPoint/SES keypoint selection that belong to a model (stored in its model
// file as the key "keypoints" of ModelConfig). Run-time choices (weights file, device, how many
// keypoints, input size) are in SuperPointOptions. Torch-free.
#pragma once

#include "mapglue/core/error.h"

namespace mapglue {

struct KeypointConfig {
  bool ses = true;                  // SES adaptive NMS; false = SuperPoint's fixed-radius NMS
  int nms_radius = 4;               // SuperPoint NMS radius (ses = false)
  double alpha = 4.0;               // SES non-linear gain of Eq. 1
  double r_min = 1.0, r_max = 7.0;  // SES radius limits of Eq. 2
  double detection_threshold = 0.0005;
  int remove_borders = 4;  // px
  void Check() const {
    Require(nms_radius >= 0, "NMS radius must be >= 0, got ", nms_radius);
    Require(alpha > 0, "SES alpha must be > 0, got ", alpha);
    Require(r_min >= 0 && r_min <= r_max, "SES radii must satisfy 0 <= r_min <= r_max, got ", r_min, ", ", r_max);
    Require(remove_borders >= 0, "border must be >= 0, got ", remove_borders);
  }
  // The JSON key of every field (core/config_json.h).
  template <class Self, class Visit>
  static void Fields(Self& self, Visit&& visit) {
    visit("ses", self.ses);
    visit("nms_radius", self.nms_radius);
    visit("alpha", self.alpha);
    visit("r_min", self.r_min);
    visit("r_max", self.r_max);
    visit("detection_threshold", self.detection_threshold);
    visit("remove_borders", self.remove_borders);
  }
};

}  // namespace mapglue
