// Registers two images with mapglue's default method and prints the result as `mapglue match`
// writes result.json. Usage: match_pair IMAGE0 IMAGE1 [METHOD]
#include <iostream>

#include <mapglue/mapglue.h>
#include <mapglue/pipeline/model.h>

int main(int argc, char** argv) {
  if (argc < 3) {
    std::cerr << "usage: " << argv[0] << " IMAGE0 IMAGE1 [METHOD]\n";
    return 2;
  }
  try {
    mapglue::MatchOptions options;
    if (argc > 3) options.method = argv[3];
    std::cerr << "default model: " << mapglue::DefaultModelPath("fastmapglue") << "\n";
    mapglue::ImageMatcher matcher(options);
    const mapglue::MatchResult result = matcher.Match(argv[1], argv[2]);
    std::cout << mapglue::ToJson(result).dump(2) << "\n";
    return result.success ? 0 : 3;
  } catch (const mapglue::Error& e) {
    std::cerr << "error: " << e.what() << "\n";
    return 1;
  }
}
