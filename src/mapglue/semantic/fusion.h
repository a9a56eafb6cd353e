// The descriptor fusion of Eq. 3: d_sal = MLP(Concat(d_str, d_sem)). The paper does not give the
// layer sizes; this is LightGlue's feed-forward shape: Linear(Ds + Dm -> Ds + Dm), LayerNorm,
// GELU, Linear(Ds + Dm -> out). Parameters are registered as `0.*`, `1.*`, `3.*` (the indices of a
// Sequential), so inside a matcher registered as `fusion` they read `fusion.0.weight` etc.
#pragma once

#include <torch/torch.h>

namespace mapglue {

class SemanticFusionImpl : public torch::nn::Module {
 public:
  explicit SemanticFusionImpl(int structural_dim = 256, int semantic_dim = 256, int out_dim = 256);

  // structural: [..., Ds] (d_str), semantic: [..., Dm] (d_sem), same leading dims. Returns d_sal
  // [..., out_dim] (not normalised, like LightGlue's projected descriptors).
  torch::Tensor forward(const torch::Tensor& structural, const torch::Tensor& semantic);

  int structural_dim, semantic_dim;
  torch::nn::Linear fc1{nullptr}, fc2{nullptr};
  torch::nn::LayerNorm norm{nullptr};
};
TORCH_MODULE(SemanticFusion);

}  // namespace mapglue
