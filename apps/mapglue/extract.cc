// `mapglue extract`: SES or SuperPoint keypoints and descriptors of one image, as safetensors.
#include <iostream>
#include <nlohmann/json.hpp>

#include "commands.h"
#include "mapglue/core/safetensors.h"
#include "mapglue/features/superpoint_extractor.h"
#include "mapglue/io/image.h"
#include "mapglue/pipeline/model.h"
#include "mapglue/semantic/semantic.h"

namespace mapglue::cli {
namespace {

class ExtractCommand : public Command {
 public:
  CLI::App* Add(CLI::App& app) override {
    CLI::App* sub = app.add_subcommand("extract", "Detect and describe keypoints of one image (SES or SuperPoint)");
    sub->add_option("image", image_, "Input image")->required();
    sub->add_option("--method", method_, "ses (saliency-guided NMS) or superpoint (fixed-radius NMS)")
        ->check(CLI::IsMember({"ses", "superpoint"}))
        ->capture_default_str();
    sub->add_option("--weights", options_.weights, "SuperPoint weights, or a mapglue model file (its SuperPoint)")->required();
    sub->add_option("--max-keypoints", options_.max_keypoints)->capture_default_str();
    sub->add_option("--max-side", options_.max_side, "Network input longer side (0 = as given)")
        ->capture_default_str();
    sub->add_option("--alpha", options_.keypoints.alpha, "SES gain of Eq. 1")->capture_default_str();
    sub->add_option("--r-min", options_.keypoints.r_min, "SES minimum radius")->capture_default_str();
    sub->add_option("--r-max", options_.keypoints.r_max, "SES maximum radius")->capture_default_str();
    sub->add_option("--nms-radius", options_.keypoints.nms_radius, "SuperPoint NMS radius")->capture_default_str();
    sub->add_option("--threshold", options_.keypoints.detection_threshold, "Detection threshold")
        ->capture_default_str();
    sub->add_option("--device", options_.device, "cpu or cuda")->capture_default_str();
    sub->add_option("--out", out_, "Output .safetensors")->required();
    sub->add_option("--semantic", semantic_.weights,
                    "MobileSAM image encoder (safetensors): adds `semantic` [N,256] (and `semantic_dense`)");
    sub->add_flag("--dense", dense_, "Also write the dense maps (scores_dense, descriptors_dense, saliency_dense)");
    return sub;
  }

  int Run() override {
    options_.keypoints.ses = method_ == "ses";
    // A SuperPoint file, or a mapglue model file whose SuperPoint (superpoint.*) is used alone.
    const SafeTensors weights = ReadSafetensors(options_.weights);
    options_.prefix = SuperPointPrefix(weights);
    SuperPointExtractor extractor(options_, weights);
    const Image image = LoadImage(image_);
    DenseMaps dense;
    Features f = extractor.Extract(image, dense_ ? &dense : nullptr);
    SemanticEmbedding embedding;
    if (!semantic_.weights.empty()) embedding = SemanticEncoder(semantic_).Describe(image, &f);

    SafeTensors file;
    const int64_t n = static_cast<int64_t>(f.size());
    std::vector<float> xy;
    for (const auto& p : f.keypoints) xy.push_back(p.x), xy.push_back(p.y);
    file.tensors["keypoints"] = TensorData::FromFloat(xy, {n, 2});
    file.tensors["scores"] = TensorData::FromFloat(f.scores, {n});
    const float* d = f.descriptors.empty() ? nullptr : f.descriptors.ptr<float>();
    file.tensors["descriptors"] =
        TensorData::FromFloat(std::vector<float>(d, d + f.descriptors.total()), {n, f.descriptors.cols});
    if (!f.semantic.empty()) {
      const float* s = f.semantic.ptr<float>();
      file.tensors["semantic"] =
          TensorData::FromFloat(std::vector<float>(s, s + f.semantic.total()), {n, f.semantic.cols});
      if (dense_) file.tensors["semantic_dense"] = embedding.dense;
    }
    if (dense_) {
      file.tensors["scores_dense"] = dense.scores;
      file.tensors["descriptors_dense"] = dense.descriptors;
      if (options_.keypoints.ses) file.tensors["saliency_dense"] = dense.saliency;
    }
    const auto& t = extractor.last_times();
    file.metadata = {{"method", method_},
                     {"image", image_},
                     {"image_size", std::to_string(image.width()) + "x" + std::to_string(image.height())},
                     {"weights", options_.weights},
                     {"coordinates", "pixels of the input image, 0-based, origin at the centre of the top-left pixel"},
                     {"options", nlohmann::json{{"max_keypoints", options_.max_keypoints},
                                                {"max_side", options_.max_side},
                                                {"alpha", options_.keypoints.alpha},
                                                {"r_min", options_.keypoints.r_min},
                                                {"r_max", options_.keypoints.r_max},
                                                {"nms_radius", options_.keypoints.nms_radius},
                                                {"detection_threshold", options_.keypoints.detection_threshold},
                                                {"remove_borders", options_.keypoints.remove_borders}}
                                     .dump()}};
    if (!f.semantic.empty()) file.metadata["semantic_weights"] = semantic_.weights;
    WriteSafetensors(out_, file);
    std::cout << "extract: " << n << " keypoints (" << method_ << ") from " << image_ << " in "
              << t.cnn + t.saliency + t.select << " s (cnn " << t.cnn << ", saliency " << t.saliency << ", nms "
              << t.select << "); wrote " << out_ << "\n";
    return 0;
  }

 private:
  std::string image_, method_ = "ses", out_;
  bool dense_ = false;
  SuperPointOptions options_;
  SemanticOptions semantic_;
};

}  // namespace

std::unique_ptr<Command> MakeExtractCommand() { return std::make_unique<ExtractCommand>(); }

}  // namespace mapglue::cli
