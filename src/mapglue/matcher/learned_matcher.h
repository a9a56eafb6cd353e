// The MapGlue matcher network behind the Matcher interface (torch-free header).
#pragma once

#include <memory>
#include <string>

#include "mapglue/core/safetensors.h"
#include "mapglue/matcher/matcher_config.h"
#include "mapglue/matcher/matches.h"

namespace mapglue {

// Loads the network's weights from `file` under `prefix` (strict; a mapglue model file keeps them
// under "matcher.", a file of the matcher alone under ""). Features must carry 256-d (or
// config.input_dim) float descriptors; semantic descriptors are used for the semantic graph when
// both feature sets have them and the config enables it.
// precision: "fp32", "bf16" or "auto" (bf16 on CPUs with AMX / AVX512-BF16), as MethodOptions.
std::unique_ptr<Matcher> MakeLearnedMatcher(const MatcherConfig& config, const SafeTensors& file,
                                            const std::string& prefix = "matcher.",
                                            const std::string& device = "cpu", const std::string& precision = "auto");

}  // namespace mapglue
