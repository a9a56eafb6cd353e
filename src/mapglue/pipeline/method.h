// A matching method: an extractor plus a matcher, built by name. The benchmark, the demo and
// `mapglue match` only see this interface, so learned models plug in beside the baselines.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "mapglue/features/features.h"
#include "mapglue/matcher/matches.h"

namespace mapglue {

struct MethodOptions {
  int max_keypoints = 2048;   // per image (paper: 2048 for all sparse methods)
  std::string device = "cpu"; // for learned methods: cpu or cuda
  std::string weights;        // for learned methods: a safetensors file ("" = the default model)
  std::string semantic_weights;  // for semantic models: MobileSAM's image encoder (safetensors)
  // Matcher arithmetic: fp32, bf16 (transformer layers in bfloat16), or auto (bf16 on CPUs with
  // AMX or AVX512-BF16, else fp32).
  std::string precision = "auto";
  // Learned models with a fine matching head (`fine.*` in the model file): refine every match's
  // image1 point with it (false: matches at the detector's pixels, as a model without the head).
  bool fine_matching = true;
  void Check() const;
};

class Method {
 public:
  // `model_file`: the weights file it runs ("" for a classical method).
  Method(std::string name, std::unique_ptr<Extractor> extractor, std::unique_ptr<Matcher> matcher,
         std::string model_file = "");
  const std::string& name() const { return name_; }
  const std::string& model_file() const { return model_file_; }
  Extractor& extractor() { return *extractor_; }
  Matcher& matcher() { return *matcher_; }

 private:
  std::string name_, model_file_;
  std::unique_ptr<Extractor> extractor_;
  std::unique_ptr<Matcher> matcher_;
};

// The names MakeMethod knows, in the order they are listed to users.
std::vector<std::string> MethodNames();

// Whether `name` is a learned model (fastmapglue, mapglue and the ablations).
bool IsLearnedMethod(const std::string& name);

// Builds a method: "sift" (ratio test 0.8), "orb" and "akaze" (Hamming, ratio test 0.8, mutual),
// "superpoint-mnn" and "ses-mnn" (SuperPoint / SES keypoints, mutual nearest neighbours; need
// options.weights), and the learned models of pipeline/model.h (fastmapglue, mapglue, ...; their
// model file is options.weights, or the installed default).
// Throws Error listing the known names for an unknown one.
std::unique_ptr<Method> MakeMethod(const std::string& name, const MethodOptions& options = {});

// The members of an ensemble name joined by '+' ("fastmapglue+sift"; one name gives one method).
// Every member gets `options` (the classical methods ignore its weight files).
std::vector<std::unique_ptr<Method>> MakeMethods(const std::string& names, const MethodOptions& options = {});

}  // namespace mapglue
