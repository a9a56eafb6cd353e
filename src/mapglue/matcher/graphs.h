// The dual graph of MapGlue (paper section IV.C): the intra-image undirected dynamic sparse graph
// (Eq. 4-5) restricting self-attention, and the inter-image directed semantic graph (Eq. 9)
// restricting cross-attention.
#pragma once

#include <torch/torch.h>

#include <utility>
#include <vector>

namespace mapglue {

// eps_l of Eq. 4 for layers 0..n_layers-1: eps_0 for l < L/2 (integer division), then
// eps_0 * 0.5^(l - L/2), never below eps_min.
std::vector<double> EpsSchedule(double eps0, int n_layers, double eps_min);

// The largest distance between two keypoints of each image: [B]. keypoints: [B, N, 2] pixels;
// valid: [B, N] bool or undefined (padding excluded).
torch::Tensor LargestKeypointDistance(const torch::Tensor& keypoints, const torch::Tensor& valid);

// Eq. 5: adjacency d(p_i, p_j) <= eps (each point is its own neighbour). keypoints [B, N, 2],
// eps [B] (one radius per image). Returns [B, N, N] bool.
torch::Tensor RadiusGraph(const torch::Tensor& keypoints, const torch::Tensor& eps);

// Eq. 9: for each keypoint of one image, the keypoints of the other image whose cosine similarity
// of semantic descriptors is in its top `fraction` (at least one). semantic0 [B, M, D],
// semantic1 [B, N, D]. Returns (graph 0 -> 1 [B, M, N], graph 1 -> 0 [B, N, M]) as bool, row i
// marking what keypoint i attends to. valid0/valid1 [B, M] / [B, N] (or undefined) keep padding
// out of the top set; the count is taken over the valid points of the other image.
std::pair<torch::Tensor, torch::Tensor> SemanticGraphs(const torch::Tensor& semantic0, const torch::Tensor& semantic1,
                                                       double fraction, const torch::Tensor& valid0,
                                                       const torch::Tensor& valid1);

}  // namespace mapglue
