#include "mapglue/matcher/matcher_config.h"

#include <nlohmann/json.hpp>

#include "mapglue/core/error.h"

namespace mapglue {

void MatcherConfig::Check() const {
  Require(input_dim > 0 && descriptor_dim > 0, "descriptor dimensions must be > 0");
  Require(num_heads > 0 && descriptor_dim % num_heads == 0 && (descriptor_dim / num_heads) % 2 == 0,
          "descriptor_dim (", descriptor_dim, ") must split into num_heads (", num_heads, ") of even size");
  Require(n_layers > 0, "n_layers must be > 0, got ", n_layers);
  Require(eps_min > 0, "eps_min must be > 0 px, got ", eps_min);
  Require(semantic_fraction > 0 && semantic_fraction <= 1, "semantic_fraction must be in (0, 1], got ",
          semantic_fraction);
  Require(semantic_dim >= 0, "semantic_dim must be >= 0 (0 = no fusion), got ", semantic_dim);
  Require(filter_threshold >= 0 && filter_threshold < 1, "filter threshold must be in [0, 1), got ", filter_threshold);
  Require(depth_confidence < 0 || depth_confidence <= 1, "depth_confidence must be <= 1 or -1 (off)");
  Require(width_confidence < 0 || width_confidence <= 1, "width_confidence must be <= 1 or -1 (off)");
}

#define MAPGLUE_MATCHER_FIELDS(X)                                                                       \
  X(input_dim) X(descriptor_dim) X(n_layers) X(num_heads) X(intra_graph) X(eps_min) X(semantic_graph) \
      X(semantic_fraction) X(semantic_dim) X(lightglue_head) X(filter_threshold) X(depth_confidence) X(width_confidence)

nlohmann::json MatcherConfig::ToJson() const {
  nlohmann::json j;
#define MAPGLUE_TO_JSON(field) j[#field] = field;
  MAPGLUE_MATCHER_FIELDS(MAPGLUE_TO_JSON)
#undef MAPGLUE_TO_JSON
  return j;
}

MatcherConfig MatcherConfig::FromJson(const nlohmann::json& j) {
  MatcherConfig c;
  for (const auto& [key, value] : j.items()) {
    bool known = false;
#define MAPGLUE_FROM_JSON(field)          \
  if (key == #field) {                    \
    value.get_to(c.field);                \
    known = true;                         \
  }
    MAPGLUE_MATCHER_FIELDS(MAPGLUE_FROM_JSON)
#undef MAPGLUE_FROM_JSON
    Require(known, "matcher config: unknown key '", key, "'");
  }
  c.Check();
  return c;
}

}  // namespace mapglue
