#include "mapglue/mapglue.h"

#include <iomanip>
#include <sstream>
#include <utility>

#include "mapglue/core/json_util.h"
#include "mapglue/core/runtime.h"
#include "mapglue/core/timer.h"
#include "mapglue/data/dataset.h"
#include "mapglue/geometry/homography.h"

namespace mapglue {

void MatchOptions::Check() const {
  model.Check();
  Require(max_side >= 0, "max_side must be >= 0 (0: images matched as given), got ", max_side);
  Require(refine_max_side > 0, "refine_max_side must be > 0, got ", refine_max_side);
  ransac.Check();
  verify.Check();
  Require(threads >= -1, "threads must be >= -1 (0: the CLI's default, -1: leave the process's), got ", threads);
}

namespace {

// Sets o's search, refinement and verification settings (verification on) on `to`: a
// RegistrationOptions or an EvalOptions, which name them alike; rotations are left to the caller.
template <typename To>
void SetMatchSettings(const MatchOptions& o, To* to) {
  CopySearchSettings(o, to);
  to->verify = true;
  to->verify_options = o.verify;
}


nlohmann::json RefinementJson(const PairResult& r) {
  if (!r.refined) return nullptr;
  const RefineHomographyResult& f = r.refinement;
  nlohmann::json j = {{"accepted", f.accepted},         {"iterations", f.iterations},   {"samples", f.num_samples},
                      {"score_before", f.score_before}, {"score_after", f.score_after}, {"update_px", f.update_px},
                      {"overlap", f.overlap},           {"seconds", r.refine_seconds}};
  if (!f.accepted) j["reason"] = f.reason;
  return j;
}

nlohmann::json PointRefinementJson(const PairResult& r) {
  if (!r.points_refined) return nullptr;
  return {{"refined", r.point_refinement.refined},
          {"matches", r.matches.size()},
          {"mean_move_px", r.point_refinement.mean_move}};
}

nlohmann::json RotationJson(const PairResult& r) {
  nlohmann::json candidates = nlohmann::json::array();
  for (const auto& c : r.rotations) candidates.push_back(ToJson(c));
  return {{"angle_deg", r.rotation_deg}, {"candidates", candidates}};
}

}  // namespace

RegistrationOptions MatchRegistration(const MatchOptions& o, const std::string& method) {
  RegistrationOptions r;
  r.rotations = o.rotations != -1 ? o.rotations : (IsLearnedMethod(method) ? 8 : 1);
  SetMatchSettings(o, &r);
  r.Check();
  return r;
}

nlohmann::json ToJson(const MatchResult& r) {
  const MatchOptions& o = r.options;
  const PairResult& p = r.registration;
  nlohmann::json j = {
      {"image0", r.source0},
      {"image1", r.source1},
      {"method", o.method},
      {"success", r.success},
      {"H_1_from_0", r.success ? HomographyJson(r.H) : nlohmann::json(nullptr)},
      {"keypoints", {p.features0.size(), p.features1.size()}},
      {"matches", p.matches.size()},
      {"inliers", r.num_inliers},
      {"residual_px", r.residual_px},
      {"verification_score", r.verification_score},
      {"rotation", RotationJson(p)},
      {"rematch", p.rematch.tried > 0 ? ToJson(p.rematch) : nlohmann::json(nullptr)},
      {"refinement", RefinementJson(p)},
      {"point_refinement", PointRefinementJson(p)},
      {"ensemble", EnsembleJson(r.candidates, r.winner)},
      {"seconds",
       {{"load", r.seconds.load},
        {"extract0", r.seconds.extract0},
        {"extract1", r.seconds.extract1},
        {"match", r.seconds.match},
        {"estimate", r.seconds.estimate},
        {"refine", r.seconds.refine},
        {"total", r.seconds.total}}},
      {"options",
       {{"method", o.method},
        {"model", r.model.empty() ? nlohmann::json(nullptr) : nlohmann::json(r.model)},
        {"threads", r.threads},
        {"semantic_weights", o.model.semantic_weights},
        {"max_keypoints", o.model.max_keypoints},
        {"max_side", o.max_side},
        {"device", o.model.device},
        {"precision", o.model.precision},
        {"extractor", r.extractor},
        {"matcher", r.matcher},
        {"matched_sizes", {{r.matched0.width(), r.matched0.height()}, {r.matched1.width(), r.matched1.height()}}},
        {"ransac", RansacJson(o.ransac)},
        {"rotations", r.rotations},
        {"stop_nfa", o.stop_nfa},
        {"orientation_scale", o.orientation_scale},
        {"orientation_keypoints", o.orientation_keypoints},
        {"rematch", o.rematch},
        {"refine", o.refine},
        {"refine_points", o.refine_points},
        {"refine_max_side", o.refine_max_side},
        {"verify",
         {{"min_inliers", o.verify.min_inliers},
          {"min_score", o.verify.min_score},
          {"sure_score", o.verify.sure_score},
          {"distinct_share", o.verify.distinct_share}}}}}};
  if (!r.success) j["failure"] = r.failure;
  return j;
}

std::string MatchesCsv(const MatchResult& r) {
  std::ostringstream csv;
  csv << "x0,y0,x1,y1,score,inlier\n" << std::setprecision(7);
  for (size_t i = 0; i < r.points0.size(); ++i)
    csv << r.points0[i].x << "," << r.points0[i].y << "," << r.points1[i].x << "," << r.points1[i].y << ","
        << r.scores[i] << "," << int(r.inliers[i]) << "\n";
  return csv.str();
}

ImageMatcher::ImageMatcher(MatchOptions options) : options_(std::move(options)) {
  options_.Check();
  if (options_.threads >= 0) InitRuntime(options_.threads);
  methods_ = MakeMethods(options_.method, options_.model);
  for (const auto& m : methods_) {
    members_.push_back({m.get(), MatchRegistration(options_, m->name()), nullptr});
    if (!m->model_file().empty()) model_files_.push_back(m->model_file());
  }
}

MatchResult ImageMatcher::Match(const std::string& path0, const std::string& path1) {
  return Run([&](int max_side) {
    LoadOptions load;
    load.max_side = max_side;
    Image image0 = LoadImage(path0, load);  // image0 first: its error is the one reported
    return std::make_pair(std::move(image0), LoadImage(path1, load));
  });
}

MatchResult ImageMatcher::Match(const Image& image0, const Image& image1) {
  // In-memory images count as given: refined once more only when matching scaled them down.
  const std::pair<cv::Size, cv::Size> given(image0.size(), image1.size());
  return Run(
      [&](int max_side) {
        return std::make_pair(ResizeToMaxSide(image0, max_side), ResizeToMaxSide(image1, max_side));
      },
      &given);
}

MatchResult ImageMatcher::Match(const Image& image0, const Image& image1, const std::vector<Features>& features1) {
  Require(features1.size() == methods_.size(), image1.source, ": ", features1.size(),
          " feature sets given for an ensemble of ", methods_.size());
  return Match(image0, image1, [&](size_t i) { return features1[i]; });
}

MatchResult ImageMatcher::Match(const Image& image0, const Image& image1, const MemberFeatureSource& features1) {
  const std::pair<cv::Size, cv::Size> given(image0.size(), image1.size());
  return Run(
      [&](int max_side) {
        return std::make_pair(ResizeToMaxSide(image0, max_side), ResizeToMaxSide(image1, max_side));
      },
      &given, &features1);
}

std::vector<Features> ImageMatcher::MemberFeatures(const Image& image) {
  std::vector<Features> out;
  for (size_t i = 0; i < methods_.size(); ++i) out.push_back(MemberFeatures(image, i));
  return out;
}

Features ImageMatcher::MemberFeatures(const Image& image, size_t member) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  Require(member < methods_.size(), "member ", member, " of an ensemble of ", methods_.size());
  const Image scaled = ResizeToMaxSide(image, options_.max_side);
  Features f = methods_[member]->extractor().Extract(scaled);
  f.image_size = scaled.size();
  return f;
}

std::string ImageMatcher::FeatureSignature(size_t member) const {
  Require(member < methods_.size(), "member ", member, " of an ensemble of ", methods_.size());
  Method& m = *methods_[member];
  std::ostringstream s;
  s << m.name() << "[" << m.extractor().Name() << "," << m.model_file() << "];";
  const MethodOptions& o = options_.model;
  s << "keypoints=" << o.max_keypoints << ";device=" << o.device << ";semantic=" << o.semantic_weights
    << ";bf16=" << UsesBFloat16(o.precision, o.device == "cpu") << ";threads=" << Threads()
    << ";max_side=" << options_.max_side;
  return s.str();
}

// `load(max_side)` gives the two images scaled to at most max_side (0: as given); `given` (when
// non-null) the sizes of the inputs, which are otherwise the files' (original_size).
template <typename Load>
MatchResult ImageMatcher::Run(Load load, const std::pair<cv::Size, cv::Size>* given,
                              const MemberFeatureSource* features1) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  Stopwatch total;
  MatchResult out;
  out.options = options_;
  Image& image0 = out.matched0;
  Image& image1 = out.matched1;
  out.seconds.load = TimeSeconds([&] { std::tie(image0, image1) = load(options_.max_side); });
  std::vector<EnsembleMember> members = members_;
  if (features1) {
    for (size_t i = 0; i < members.size(); ++i)
      members[i].features1 = [features1, i, &image1] {
        Features f = (*features1)(i);
        Require(f.image_size == image1.size(), image1.source, ": features given for a ", f.image_size.width, " x ",
                f.image_size.height, " image, matched at ", image1.width(), " x ", image1.height());
        return f;
      };
  }
  const EnsembleResult ensemble = RegisterEnsemble(members, image0, image1, options_.classical_first);
  PairResult r = ensemble.best;
  const RegistrationOptions& registration = members_[ensemble.winner].options;

  // Back to the input images' pixels: undo the loading resize.
  const Homography s0 = image0.from_original, s1 = image1.from_original;
  Homography h_full = Normalize(Invert(s1) * r.homography.H * s0);
  const cv::Size input0 = given ? given->first : image0.original_size;
  const cv::Size input1 = given ? given->second : image1.original_size;
  const bool scaled = image0.size() != input0 || image1.size() != input1;
  if (registration.refine && r.homography.success && scaled) {
    // Once more at the input resolution (up to refine_max_side), from the matched one's result.
    const auto [full0, full1] = load(options_.refine_max_side);
    const Homography f0 = full0.from_original, f1 = full1.from_original;
    PairResult at_full = r;
    at_full.homography.H = Normalize(f1 * h_full * Invert(f0));
    RefineRegistration(&at_full, full0, full1, registration.Refinement());
    r.refinement = at_full.refinement;
    r.refine_seconds = at_full.refine_seconds;  // its own time and the full-resolution pass
    h_full = Normalize(Invert(f1) * at_full.homography.H * f0);
    r.homography.H = Normalize(s1 * h_full * Invert(s0));
  }
  const size_t m = r.points0.size();
  out.points0.reserve(m);
  out.points1.reserve(m);
  for (size_t i = 0; i < m; ++i) {
    out.points0.push_back(Project(Invert(s0), cv::Point2d(r.points0[i])));
    out.points1.push_back(Project(Invert(s1), cv::Point2d(r.points1[i])));
  }
  out.scores = r.matches.scores;
  out.inliers.assign(m, 0);
  for (size_t i = 0; i < r.homography.inliers.size() && i < m; ++i) out.inliers[i] = r.homography.inliers[i];

  out.verification_score = VerifyRegistration(&r, image0, image1, options_.verify);
  out.success = r.homography.success;
  out.failure = r.homography.failure;
  out.H = h_full;
  out.num_inliers = r.homography.num_inliers;
  out.residual_px = r.homography.residual_px;
  Method& winner = *methods_[ensemble.winner];
  out.method = winner.name();
  out.extractor = winner.extractor().Name();
  out.matcher = winner.matcher().Name();
  out.model = winner.model_file();
  out.threads = Threads();
  out.rotations = members_.front().options.rotations;
  out.source0 = image0.source;
  out.source1 = image1.source;
  out.seconds.extract0 = r.times.extract0;
  out.seconds.extract1 = r.times.extract1;
  out.seconds.match = r.times.match;
  out.seconds.estimate = r.times.estimate;
  out.seconds.refine = r.refine_seconds;
  out.candidates = ensemble.candidates;
  out.winner = ensemble.winner;
  if (out.candidates.size() < 2) out.candidates.clear();
  out.registration = std::move(r);
  out.seconds.total = total.seconds();
  return out;
}

Features ImageMatcher::Extract(const Image& image) {
  std::lock_guard<std::recursive_mutex> lock(mutex_);
  const Image scaled = ResizeToMaxSide(image, options_.max_side);
  Features f = methods_.front()->extractor().Extract(scaled);
  const Homography back = Invert(scaled.from_original * Invert(image.from_original));
  for (auto& k : f.keypoints) {
    const cv::Point2d p = Project(back, cv::Point2d(k));
    k = cv::Point2f(float(p.x), float(p.y));
  }
  f.image_size = image.size();
  return f;
}

nlohmann::json MethodOptionsJson(const std::vector<std::unique_ptr<Method>>& members, const MethodOptions& options) {
  std::string extractors, matchers, models;
  for (const auto& m : members) {
    extractors += (extractors.empty() ? "" : "+") + m->extractor().Name();
    matchers += (matchers.empty() ? "" : "+") + m->matcher().Name();
    if (!m->model_file().empty()) models += (models.empty() ? "" : "+") + m->model_file();
  }
  return {{"extractor", extractors},
          {"matcher", matchers},
          {"max_keypoints", options.max_keypoints},
          {"weights", models},  // the files run (the installed default when none was given)
          {"threads", Threads()},
          {"semantic_weights", options.semantic_weights},
          {"device", options.device},
          {"precision", options.precision},
          {"fine_matching", options.fine_matching}};
}

EvalOptions MatchPreset(EvalOptions base) {
  const MatchOptions m;
  base.rotations = m.rotations;
  SetMatchSettings(m, &base);
  base.preset = "match";
  return base;
}

nlohmann::json EvaluateMethod(const std::string& dataset, const std::string& pairs, const std::string& method,
                              const MethodOptions& method_options, const EvalOptions& options) {
  options.Check();
  Dataset data = OpenDataset(dataset);
  if (!pairs.empty()) data = SelectPairs(data, pairs);
  const auto members = MakeMethods(method, method_options);
  std::vector<Method*> pointers;
  for (const auto& m : members) pointers.push_back(m.get());
  nlohmann::json j = ReportToJson(RunBenchmark(data, dataset, pointers, options));
  j["options"]["method_options"] = MethodOptionsJson(members, method_options);
  return j;
}

}  // namespace mapglue
