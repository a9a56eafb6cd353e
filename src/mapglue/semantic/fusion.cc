#include <torch/torch.h>

#include "mapglue/semantic/fusion.h"

#include "mapglue/core/error.h"

namespace mapglue {

SemanticFusionImpl::SemanticFusionImpl(int structural_dim, int semantic_dim, int out_dim)
    : structural_dim(structural_dim), semantic_dim(semantic_dim) {
  const int in = structural_dim + semantic_dim;
  fc1 = register_module("0", torch::nn::Linear(in, in));
  norm = register_module("1", torch::nn::LayerNorm(torch::nn::LayerNormOptions({in}).elementwise_affine(true)));
  fc2 = register_module("3", torch::nn::Linear(in, out_dim));  // index 2 is the parameter-free GELU
}

torch::Tensor SemanticFusionImpl::forward(const torch::Tensor& structural, const torch::Tensor& semantic) {
  Require(structural.size(-1) == structural_dim && semantic.size(-1) == semantic_dim,
          "semantic fusion: expected descriptors of ", structural_dim, " and ", semantic_dim, " channels, got ",
          structural.size(-1), " and ", semantic.size(-1));
  Require(structural.sizes().slice(0, structural.dim() - 1) == semantic.sizes().slice(0, semantic.dim() - 1),
          "semantic fusion: structural and semantic descriptors differ in their leading dimensions");
  const torch::Tensor x = torch::cat({structural, semantic}, -1);
  return fc2->forward(torch::gelu(norm->forward(fc1->forward(x)), "none"));
}

}  // namespace mapglue
