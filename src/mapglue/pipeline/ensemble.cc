// The ensemble (RegisterEnsemble): every member registers the pair, one registration is kept.
#include <algorithm>
#include <limits>
#include <nlohmann/json.hpp>
#include <numeric>
#include <utility>

#include "mapglue/core/json_util.h"
#include "mapglue/core/timer.h"
#include "mapglue/geometry/metrics.h"
#include "mapglue/pipeline/pipeline.h"

namespace mapglue {

nlohmann::json EnsembleJson(const std::vector<EnsembleCandidate>& candidates, size_t winner) {
  if (candidates.size() < 2) return nullptr;
  nlohmann::json list = nlohmann::json::array();
  for (const auto& c : candidates)
    list.push_back({{"method", c.method},
                    {"success", c.success},
                    {"matches", c.matches},
                    {"inliers", c.inliers},
                    {"rotation_deg", c.rotation_deg},
                    {"verification_score", c.score},
                    {"agreeing", c.agreeing},
                    {"log10_nfa", c.log10_nfa},
                    {"cross_log10_nfa", c.cross_log10_nfa},
                    {"null_log10_nfa", c.null_log10_nfa},
                    {"skipped", c.skipped},
                    {"refused", c.refused},
                    {"failure", c.success ? nlohmann::json(nullptr) : nlohmann::json(c.failure)},
                    {"seconds", c.seconds},
                    {"estimate", c.success ? HomographyJson(c.H) : nlohmann::json(nullptr)}});
  return {{"winner", candidates[winner].method}, {"candidates", list}};
}

size_t ChooseEnsembleWinner(const std::vector<EnsembleCandidate>& candidates, const std::vector<size_t>& succeeded,
                            bool agree) {
  if (succeeded.empty()) return 0;
  const size_t first = succeeded.front();
  if (agree) return first;
  // The first is kept over others that none of its matches support and whose own evidence, net
  // of their null, is less than 1 / kEnsembleUnsupportedShare times its own.
  bool keep_first = candidates[first].log10_nfa <= kEnsembleFirstMeaningful;
  for (size_t a = 1; a < succeeded.size() && keep_first; ++a) {
    const EnsembleCandidate& other = candidates[succeeded[a]];
    keep_first = other.cross_log10_nfa > kEnsembleMinCrossSupport &&
                 candidates[first].log10_nfa <= kEnsembleUnsupportedShare * (other.log10_nfa - other.null_log10_nfa);
  }
  if (keep_first) return first;
  size_t winner = first;
  double best = std::numeric_limits<double>::infinity();
  for (const size_t i : succeeded) {
    const double evidence = candidates[i].Evidence();
    if (evidence < best) best = evidence, winner = i;
  }
  return winner;
}

EnsembleResult RegisterEnsemble(const std::vector<EnsembleMember>& members, const Image& image0, const Image& image1,
                                bool classical_first) {
  Require(!members.empty(), "an ensemble needs at least one method");
  for (size_t i = 0; i < members.size(); ++i)
    Require(members[i].method != nullptr, "ensemble member ", i, " has no method");
  EnsembleResult out;
  out.candidates.resize(members.size());
  // The choice's order: classical members first (their sub-pixel keypoints are kept when the
  // members agree). The run order: learned members first unless `classical_first`, so that one
  // at its early stop spares the others (RegisterEnsemble's comment in pipeline.h).
  std::vector<size_t> order(members.size());
  std::iota(order.begin(), order.end(), size_t{0});
  std::stable_partition(order.begin(), order.end(),
                        [&](size_t i) { return !IsLearnedMethod(members[i].method->name()); });
  std::vector<size_t> run_order = order;
  if (!classical_first)
    std::stable_partition(run_order.begin(), run_order.end(),
                          [&](size_t i) { return IsLearnedMethod(members[i].method->name()); });
  std::vector<PairResult> results(members.size());
  bool stopped = false;
  for (const size_t i : run_order) {
    const EnsembleMember& m = members[i];
    EnsembleCandidate& c = out.candidates[i];
    c.method = m.method->name();
    if (stopped) {
      c.skipped = true;
      continue;
    }
    Stopwatch watch;
    PairResult& r = results[i];
    r = m.features1 ? RegisterFeatures(*m.method, image0, image1, m.features1, m.options)
                    : RegisterPair(*m.method, image0, image1, m.options);
    c.success = r.homography.success;
    c.failure = r.homography.failure;
    c.matches = static_cast<int>(r.matches.size());
    c.inliers = r.homography.num_inliers;
    c.rotation_deg = r.rotation_deg;
    c.H = r.homography.H;
    const bool verify = c.success && m.options.verify;
    c.score = members.size() > 1 || verify ? VerificationScore(r, image0, image1) : (c.success ? 0.0 : -1.0);
    // A registration the verification would refuse is not a candidate: it cannot be chosen, stop
    // the others, or win over one that verifies.
    if (verify) {
      const std::string failure = VerificationFailure(r, c.score, m.options.verify_options);
      if (!failure.empty()) c.success = false, c.refused = true, c.failure = failure;
    }
    if (c.success) {
      MatchAgreement(r.homography.H, r.points0, r.points1, m.options.ransac.threshold, image1.rgb.size(), &c.agreeing,
                     &c.log10_nfa);
    }
    c.seconds = watch.seconds();
    stopped = c.success && m.options.stop_nfa < 0 && c.log10_nfa <= m.options.stop_nfa;
  }
  // Two registrations of image0 agree when their H are within twice the RANSAC threshold at
  // image0's corners.
  const auto same = [&](const Homography& a, const Homography& b, double threshold) {
    return MeanCornerError(a, b, image0.size()) < 2 * threshold;
  };
  // The other members' matches as independent evidence for each H: a wrong H that the learned
  // model's clustered wrong matches support finds no support among SIFT's, a right one does.
  for (size_t i = 0; i < members.size(); ++i) {
    EnsembleCandidate& c = out.candidates[i];
    if (!c.success) continue;
    const double threshold = members[i].options.ransac.threshold;
    for (size_t j = 0; j < members.size(); ++j) {
      if (j == i || out.candidates[j].skipped) continue;
      int agreeing = 0;
      double nfa = 0;
      MatchAgreement(results[i].homography.H, results[j].points0, results[j].points1, threshold, image1.rgb.size(),
                     &agreeing, &nfa);
      c.cross_log10_nfa += nfa;
    }
    // The member's own null: that of the rotation search's finalist it kept.
    if (const RotationCandidate* kept = KeptFinalist(results[i])) c.null_log10_nfa = kept->null_log10_nfa;
  }
  std::vector<size_t> succeeded;
  for (const size_t i : order)
    if (out.candidates[i].success) succeeded.push_back(i);
  bool agree = true;
  for (size_t a = 0; a < succeeded.size(); ++a)
    for (size_t b = a + 1; b < succeeded.size(); ++b) {
      const size_t i = succeeded[a], j = succeeded[b];
      agree = agree && same(results[i].homography.H, results[j].homography.H,
                            std::max(members[i].options.ransac.threshold, members[j].options.ransac.threshold));
    }
  out.winner = ChooseEnsembleWinner(out.candidates, succeeded, agree);
  out.best = std::move(results[out.winner]);
  return out;
}

}  // namespace mapglue
