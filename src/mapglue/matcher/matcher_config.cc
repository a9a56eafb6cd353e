#include "mapglue/matcher/matcher_config.h"

#include "mapglue/core/config_json.h"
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

nlohmann::json MatcherConfig::ToJson() const {
  return ConfigToJson(*this);
}

MatcherConfig MatcherConfig::FromJson(const nlohmann::json& j) {
  return CheckedConfigFromJson<MatcherConfig>(j, "matcher config");
}

}  // namespace mapglue
