// Small helpers shared by the subcommands.
#pragma once

#include <CLI/CLI.hpp>
#include <string>

#include "mapglue/mapglue.h"

namespace mapglue::cli {

// The registration stages' flags of `match` and `demo`, bound to a MatchOptions.
struct RegistrationFlags {
  std::string refine = "on", refine_points = "on";
  bool draw_outliers = false;

  void Add(CLI::App* sub, MatchOptions* options) {
    sub->add_option("--rotations", options->rotations,
                    "Rotation search: image0 turned by k * 360 / N (N = 1, 2, 4, 8), the quarter turns first; "
                    "default 8 for learned methods, 1 for classical ones. The best two orientations (the image "
                    "as given first when its evidence is within 80 % of the best) are re-matched, refined and "
                    "verified (the second only if its evidence reaches 60 % of a first that verified); the "
                    "strongest that verifies is kept");
    sub->add_option("--stop-nfa", options->stop_nfa,
                    "Early stop: a rotation or ensemble member whose matches reach this log10 NFA ends the "
                    "search (0: try all)")
        ->capture_default_str();
    sub->add_option("--orientation-scale", options->orientation_scale,
                    "The rotation search's candidates are matched with both images scaled by this, and only the "
                    "best at full resolution (1: every candidate at full resolution)")
        ->capture_default_str();
    sub->add_option("--orientation-keypoints", options->orientation_keypoints,
                    "At most this many keypoints per image (the strongest) in the rotation search's "
                    "orientation pass (0: all)")
        ->capture_default_str();
    sub->add_option("--rematch", options->rematch,
                    "Re-match passes: image0 warped onto image1 by the H found and matched again, kept when its "
                    "matches agree more strongly (0: off)")
        ->capture_default_str();
    sub->add_option("--ransac-sampler", options->ransac.sampler,
                    "uniform, or prosac (most confident matches sampled first)")
        ->capture_default_str();
    sub->add_option("--ransac-refit", options->ransac.refit_scale,
                    "Robust refit of the consensus model over all matches within this many px (0 = off)")
        ->capture_default_str();
    sub->add_option("--ransac-model", options->ransac.model,
                    "affine (6 parameters: orthorectified imagery, maps, satellite scenes), or homography (8: oblique "
                    "views)")
        ->check(CLI::IsMember({"homography", "affine"}))
        ->capture_default_str();
    sub->add_option("--refine", refine, "Structure refinement of the homography: on or off")
        ->check(CLI::IsMember({"on", "off"}))
        ->capture_default_str();
    sub->add_option("--refine-points", refine_points,
                    "Sub-cell refinement of the matched points on image1's descriptor map (learned methods): on or "
                    "off")
        ->check(CLI::IsMember({"on", "off"}))
        ->capture_default_str();
    sub->add_flag("--draw-outliers", draw_outliers, "matches.png: draw the outliers too (faint red)");
    sub->add_option("--min-inliers", options->verify.min_inliers, "A success needs at least this many inliers")
        ->capture_default_str();
    sub->add_option("--min-verification", options->verify.min_score,
                    "A success needs the images' structure NCC under H to reach this")
        ->capture_default_str();
    sub->add_option("--sure-verification", options->verify.sure_score,
                    "Under this structure NCC, a rotation search's registration also needs its matches to back it "
                    "at least twice as strongly (log10 NFA) as any other orientation's H (-1: off)")
        ->capture_default_str();
  }
  // The flags that are not bound directly, into `options`.
  void Apply(MatchOptions* options) const {
    options->refine = refine == "on";
    options->refine_points = refine_points == "on";
  }
};

}  // namespace mapglue::cli
