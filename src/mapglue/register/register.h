// Registration of an image (SRC) to a reference raster (REF) of any size, for GIS work: a coarse
// match at reduced resolution, fine matches on full-resolution tiles, control points from every
// tile and one robust global model (homography, affine, polynomial), everything read by windows.
//
//   mapglue::Registrar registrar(match_options, register_options);
//   mapglue::RegisterResult r = registrar.Register("map.png", "ortho.tif");
//   if (r.success) r.fit.model.Forward(src_pixel);  // -> REF pixel; r.ref_georef.ToMap(...) -> map
//
// Pixels are 0-based with the origin at the centre of the top-left pixel (the library's
// convention); the georeferenced writers convert to GDAL's corner convention. This header does
// not include libtorch or GDAL.
#pragma once

#include <functional>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "mapglue/geometry/gcp_model.h"
#include "mapglue/io/raster.h"
#include "mapglue/mapglue.h"
#include "mapglue/register/feature_cache.h"

namespace mapglue {

struct RegisterOptions {
  // The global model: homography, affine, poly2 or poly3 (GcpTransformNames()).
  std::string transform = "homography";
  // The coarse match reads both images with their longer side at most this (decimated GDAL reads,
  // overviews when present: a huge raster is never decoded whole).
  int coarse_side = 1024;
  // When SRC has a georeferencing of its own, REF is searched only within SRC's footprint widened
  // by this many REF pixels (< 0: a quarter of the footprint's longer side, at least 256 px), and
  // both are read for the coarse match at one ground resolution (the larger at coarse_side).
  double search_margin = -1;
  // With both georeferenced, a coarse match whose scale at SRC's centre differs from theirs by
  // more than this factor is refused however well its matches agree (wrong matches clustered on
  // a reduced, smooth REF can verify a wrong H); 0: no check.
  double georef_scale_tolerance = 1.5;
  // Multi-scale coarse search. When that first coarse match fails verification and SRC's scale
  // against REF is known (both georeferenced), REF is searched again at up to coarse_levels finer
  // levels, each about twice as fine, REF read at a power of two of its pixels: SRC (its centre
  // when larger) at half of coarse_side against REF windows of coarse_side on a fixed grid (one
  // every coarse_side / 2 px, so that any footprint of half a window lies inside one), those
  // nearest SRC's predicted place first, at most coarse_windows per level. The first level with a
  // verified match ends the search; within a level the verified match with the lowest match NFA
  // (Log10MatchNfa) wins.
  int coarse_levels = 3;
  int coarse_windows = 16;
  // Scale search, when SRC's scale against REF is unknown (either lacks a georeferencing) and the
  // first coarse match fails verification: each relative scale (REF px per SRC px) is searched
  // as a windowed level; the verified match with the lowest match NFA over all of them is kept.
  // Scales within a factor sqrt(2) of what the first match assumed are skipped. Empty: no search.
  std::vector<double> scales = {1, 2, 0.5, 4, 0.25};
  // The fine stage runs when the coarse match saw either image reduced. Its tiles are the cells
  // of a fixed grid over REF, tile_size px on a side at the matching resolution (the coarser of
  // SRC's and REF's, snapped to a power of two of REF's pixels), one every half cell. A cell is
  // matched on its part that SRC's footprint covers whole (an axis-aligned rectangle), SRC warped
  // into it by the coarse model; the tiles are the cells whose part is at least min_tile_cover of
  // them (edge cells included). Cells do not depend on the source, so REF's features of a cell are
  // extracted once per batch. A SRC that covers no cell that much is matched on the part of the
  // cell holding its centre.
  bool fine = true;
  int tile_size = 1024;
  double min_tile_cover = 0.25;
  // At most this many tiles (a larger set is thinned to cells spread over the footprint).
  int max_tiles = 9;
  // SRC is read around a cell's footprint under the coarse model with this margin (pixels at
  // the matching resolution).
  double tile_margin = 64;
  // A tile is rejected when its correction of the coarse model moves a tile corner by more than
  // this (pixels at the matching resolution): a wrong local match, not a refinement.
  double max_tile_shift = 48;
  // Control points per tile: a grid x grid lattice over the tile through its refined model
  // (coarse_grid x coarse_grid over SRC when only the coarse match ran).
  int grid = 3;
  int coarse_grid = 5;
  // A control point is an inlier of the global model within this many REF pixels; 0: 3 pixels
  // of the matching resolution.
  double gcp_threshold = 0;
  // GDAL's block cache, MiB (bounds the memory of windowed reads).
  int gdal_cache_mb = 256;
  // REF's features per window (coarse windows and fine cells) are kept for the Registrar's life,
  // up to cache_memory_mb, and in this folder across runs ("": in memory only).
  std::string cache_dir;
  int cache_memory_mb = 512;
  void Check() const;
};

struct RegisterTile {
  cv::Rect src_window;         // SRC pixels
  cv::Rect ref_window;         // REF pixels read for it: its grid cell
  cv::Rect ref_matched;        // the part of ref_window matched (SRC covers it whole)
  double scale = 1;            // matching pixels per SRC pixel
  bool used = false;
  std::string reason;          // why it was rejected
  int matches = 0, inliers = 0;
  double verification_score = -1;
  double shift_px = 0;         // largest corner move of its correction, matching pixels
  int num_points = 0;          // control points it gave
  double seconds = 0;
};

struct RegisterPoint {
  cv::Point2d src, ref;        // SRC and REF pixels
  int tile = -1;               // index into RegisterResult::tiles; -1: from the coarse match
  cv::Point2d residual;        // model(src) - ref, REF pixels
  bool inlier = false;
};

// One try of the coarse search: the whole search window, a finer level, or a scale hypothesis.
struct CoarseAttempt {
  std::string kind;          // "whole", "level" or "scale"
  double scale = 0;          // the REF px per SRC px it assumed (0: as both were read)
  double ref_px_per_px = 1;  // REF px per matched px
  cv::Rect src_window;       // SRC pixels matched
  int windows = 0;           // REF windows matched
  bool verified = false;     // one of them verified
  double log10_nfa = 0;      // the best verified window's match NFA
  cv::Rect ref_window;       // that window (REF pixels)
  double seconds = 0;
  std::string note;  // why it was skipped or failed
};

struct RegisterSeconds {
  double coarse = 0, fine = 0, fit = 0, total = 0;
};

struct RegisterResult {
  bool success = false;
  std::string failure;  // why not, when !success
  std::string src, ref;
  cv::Size src_size, ref_size;
  Georeference src_georef, ref_georef;
  bool searched_by_georef = false;  // the search window came from SRC's own georeferencing
  cv::Rect search_window;           // REF pixels the coarse match saw
  double georef_ref_px_per_src_px = 0;  // SRC's scale from the two georeferencings (0: unknown)
  MatchResult coarse;               // H maps SRC pixels to REF pixels
  std::vector<CoarseAttempt> coarse_attempts;  // in order; the kept one is `coarse`
  double ref_px_per_src_px = 1;     // local scale of the coarse model at SRC's centre
  bool fine_stage = false;          // the tiles ran
  std::vector<RegisterTile> tiles;
  std::vector<RegisterPoint> points;
  GcpFitResult fit;                 // the global model, fitted to `points`
  double gcp_threshold = 0;         // resolved, REF pixels
  // REF's feature sets for this source (one per window and ensemble member that ran: a member the
  // early stop skips extracts none): extracted, reused, read from the cache folder.
  FeatureCacheStats ref_features;
  std::vector<std::string> warnings;  // e.g. a corrupt cache entry that was recomputed
  RegisterSeconds seconds;
  RegisterOptions options;
};

// report.json: the model in pixels and (with a georeferenced REF) map units, each control point
// with its residual in pixels and map units, RMS, tiles used and rejected, timings, options.
nlohmann::json RegisterReportJson(const RegisterResult& result);

// Reports what it is doing: a stage name and (for tiles) done / total.
using RegisterProgress = std::function<void(const std::string& stage, int done, int total)>;

// Registers sources against references. Builds the matchers once (a coarse one with the options'
// rotation search, a fine one without, both with structure refinement); REF's features are
// extracted once per window and ensemble member, when that member first runs on the window
// (FeatureCache), and reused across sources.
class Registrar {
 public:
  Registrar(const MatchOptions& match, const RegisterOptions& options);
  const RegisterOptions& options() const { return options_; }
  // REF feature sets over the Registrar's life.
  const FeatureCacheStats& ref_feature_stats() const { return cache_.stats(); }
  // Throws Error naming the file when SRC or REF cannot be read; a registration that fails is a
  // result with success = false and the reason.
  RegisterResult Register(const std::string& src, const std::string& ref, const RegisterProgress& progress = {});

 private:
  struct CoarseTry;
  std::shared_ptr<const Image> ReferenceImage(const std::string& ref, const cv::Rect& window, const cv::Size& size,
                                              int max_side);
  // `matcher`'s features of `image`, REF's `window`, one member at a time as the match asks for
  // them (a member the early stop skips is never extracted), from the cache (counted in
  // r->ref_features); with a crop (pixels of `image`), those inside it, in its pixels. Holds
  // `image` by reference: for a Match call that follows at once.
  ImageMatcher::MemberFeatureSource ReferenceFeatures(ImageMatcher& matcher, const Image& image, RegisterResult* r,
                                                      const cv::Rect& window, const cv::Rect& crop = {});
  CoarseTry WholeAttempt(RegisterResult* r);
  CoarseTry GridAttempt(RegisterResult* r, const std::string& kind, double scale, double ref_px_per_px, double margin);
  CoarseTry CoarseSearch(RegisterResult* r, double margin);
  void FineStage(RegisterResult* r, const RegisterProgress& progress);

  RegisterOptions options_;
  ImageMatcher coarse_, fine_;
  FeatureCache cache_;
  std::string model_identity_;  // FileIdentity of the model files (part of the cache keys)
  std::map<std::string, std::shared_ptr<const Image>> reference_cache_;  // REF path + window + size -> image
};

}  // namespace mapglue
