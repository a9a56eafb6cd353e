// libFuzzer target: the configuration readers (core/config_json.h) on arbitrary JSON, through the
// structs that use them: TrainConfig (every nested group: model, data, sources), ModelConfig and
// MatcherConfig (read and checked). A bad value must be an Error naming the key, never a crash or another
// exception; what reads must write back to JSON that reads to the same.
#include <cstddef>
#include <cstdint>
#include <nlohmann/json.hpp>

#include "mapglue/core/config_json.h"
#include "mapglue/core/error.h"
#include "mapglue/matcher/matcher_config.h"
#include "mapglue/pipeline/model.h"
#include "mapglue/train/train_config.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace mapglue;
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(data, data + size);
  } catch (const nlohmann::json::exception&) {
    return 0;  // not JSON: the callers report nlohmann's message with the file's name
  }
  TrainConfig c;
  bool read = true;
  try {
    ConfigFromJson(j, "fuzz", &c);
  } catch (const Error&) {
    read = false;
  }
  if (read) {  // outside the try: an Error here is a failure the fuzzer reports
    const nlohmann::json written = ConfigToJson(c);
    TrainConfig back;
    ConfigFromJson(written, "fuzz", &back);
    if (ConfigToJson(back) != written) __builtin_trap();
  }
  try {
    (void)MatcherConfig::FromJson(j);
  } catch (const Error&) {
  }
  try {
    (void)ModelConfig::FromJson(j);
  } catch (const Error&) {
  }
  return 0;
}
