#include <torch/torch.h>

#include "mapglue/matcher/learned_matcher.h"

#include <fstream>
#include <string>

#include "mapglue/core/error.h"
#include "mapglue/core/runtime.h"
#include "mapglue/core/torch_util.h"
#include "mapglue/matcher/mapglue_net.h"

namespace mapglue {

namespace {

class LearnedMatcher : public Matcher {
 public:
  LearnedMatcher(const MatcherConfig& config, const SafeTensors& file, const std::string& prefix,
                 const std::string& device, const std::string& precision)
      : net_(config), device_(ParseDevice(device)) {
    LoadStateDict(*net_, file, prefix);
    net_->eval();
    net_->SetBFloat16(UsesBFloat16(precision, device_.is_cpu()));
    net_->to(device_);
  }

  std::string Name() const override {
    return std::string(net_->config().lightglue_head ? "lightglue-head" : "mapglue") + (net_->bfloat16() ? "-bf16" : "");
  }

  Matches Match(const Features& f0, const Features& f1) override {
    Matches m;
    if (f0.size() == 0 || f1.size() == 0) return m;
    const int dim = net_->config().input_dim;
    Require(!f0.binary() && !f1.binary() && f0.descriptors.cols == dim && f1.descriptors.cols == dim,
            "the learned matcher needs ", dim, "-d float descriptors (got ", f0.descriptors.cols, " and ",
            f1.descriptors.cols, ")");
    torch::NoGradGuard no_grad;
    MatcherInput in;
    // The descriptors are read in place (the network does not write to its inputs).
    in.keypoints0 = Input(PointsToTensor(f0.keypoints)), in.keypoints1 = Input(PointsToTensor(f1.keypoints));
    in.descriptors0 = Input(MatView(f0.descriptors)), in.descriptors1 = Input(MatView(f1.descriptors));
    in.image_size0 = Size(f0), in.image_size1 = Size(f1);
    if (!f0.semantic.empty() && !f1.semantic.empty())
      in.semantic0 = Input(MatView(f0.semantic)), in.semantic1 = Input(MatView(f1.semantic));
    const MatcherOutput out = net_->forward(in);
    const torch::Tensor matches0 = out.matches.matches0[0].to(torch::kCPU);
    const torch::Tensor scores0 = out.matches.scores0[0].to(torch::kCPU);
    const auto idx = matches0.accessor<int64_t, 1>();
    const auto sc = scores0.accessor<float, 1>();
    for (int64_t i = 0; i < matches0.size(0); ++i) {
      if (idx[i] < 0) continue;
      m.indices0.push_back(static_cast<int>(i));
      m.indices1.push_back(static_cast<int>(idx[i]));
      m.scores.push_back(sc[i]);
    }
    return m;
  }

 private:
  // [N, ...] on the CPU -> [1, N, ...] on the matcher's device.
  torch::Tensor Input(const torch::Tensor& t) const { return t.unsqueeze(0).to(device_); }
  torch::Tensor Size(const Features& f) const {
    Require(f.image_size.width > 0 && f.image_size.height > 0, "features without an image size");
    return torch::tensor({static_cast<float>(f.image_size.width), static_cast<float>(f.image_size.height)})
        .view({1, 2})
        .to(device_);
  }

  MapGlueNet net_;
  torch::Device device_;
};

}  // namespace

std::unique_ptr<Matcher> MakeLearnedMatcher(const MatcherConfig& config, const SafeTensors& file,
                                            const std::string& prefix, const std::string& device,
                                            const std::string& precision) {
  return std::make_unique<LearnedMatcher>(config, file, prefix, device, precision);
}

}  // namespace mapglue
