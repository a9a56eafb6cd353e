// Options of the MapGlue matcher network (torch-free, so configs travel in JSON and CLIs).
#pragma once

#include <nlohmann/json_fwd.hpp>

namespace mapglue {

struct MatcherConfig {
  int input_dim = 256;        // descriptor length fed in (an input projection when != descriptor_dim)
  int descriptor_dim = 256;   // d
  int n_layers = 9;           // L
  int num_heads = 4;
  bool intra_graph = true;    // Eq. 4-5: self-attention within eps_l
  double eps_min = 64;        // px, floor of eps_l (paper: 50-100 best)
  bool semantic_graph = true; // Eq. 9: cross-attention within the semantic top set (needs semantics)
  double semantic_fraction = 0.5;
  int semantic_dim = 0;       // > 0: fuse semantic descriptors of this length into the input (Eq. 3)
  bool lightglue_head = false;  // false: MapGlue dual softmax (Eq. 11-12); true: LightGlue's dustbins
  double filter_threshold = 0.1;  // tau
  double depth_confidence = -1;   // LightGlue early stopping: stop when this fraction is confident (-1 off)
  double width_confidence = -1;   // LightGlue point pruning (-1 off)
  void Check() const;
  nlohmann::json ToJson() const;
  // Reads the fields present in `j` over the defaults; an unknown key is an Error naming it.
  static MatcherConfig FromJson(const nlohmann::json& j);
  // The JSON key of every field (core/config_json.h).
  template <class Self, class Visit>
  static void Fields(Self& self, Visit&& visit) {
    visit("input_dim", self.input_dim);
    visit("descriptor_dim", self.descriptor_dim);
    visit("n_layers", self.n_layers);
    visit("num_heads", self.num_heads);
    visit("intra_graph", self.intra_graph);
    visit("eps_min", self.eps_min);
    visit("semantic_graph", self.semantic_graph);
    visit("semantic_fraction", self.semantic_fraction);
    visit("semantic_dim", self.semantic_dim);
    visit("lightglue_head", self.lightglue_head);
    visit("filter_threshold", self.filter_threshold);
    visit("depth_confidence", self.depth_confidence);
    visit("width_confidence", self.width_confidence);
  }
};

}  // namespace mapglue
