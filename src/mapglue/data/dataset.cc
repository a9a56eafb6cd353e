// Readers of the supported dataset layouts (see dataset.h and ../shared/data/README.md).
//
// Ground-truth conventions, all converted to H_1_from_0 in 0-based pixels:
//   srif     gt_{i}.txt: 2x3 affine, pair{i}_1 -> pair{i}_2, in pixel-corner coordinates (pixel
//            centres at index + 0.5): H0 = T^-1 [gt; 0 0 1] T with T = translate(0.5, 0.5).
//            The dataset's notes call it 1-based (T = translate(1, 1)), but on the rotated
//            Optical-Depth pairs, where the two differ by 1.4-2 px, the images fit the half-pixel
//            reading clearly better (DatasetConvention.SrifGroundTruthIsPixelCornerBased).
//   nirvis   GT_{i}.txt: 3x3 rows, 0-based, VIS_{i} -> NIR_TF_{i}.
//   mapdata  NNN/k/H_R_from_L.txt: 3x3 rows, 0-based, L -> R. When the file is absent the pair is
//            taken as aligned (identity ground truth); the annotation tool always writes it.
//   aligned, suffix: identity. csv: optional 9 numbers row-major, 0-based (without: aligned).
#include "mapglue/data/dataset.h"

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <fstream>
#include <map>
#include <optional>
#include <regex>
#include <set>
#include <sstream>

#include "mapglue/core/error.h"
#include "mapglue/core/text.h"
#include "mapglue/data/ground_truth_file.h"

namespace mapglue {
namespace {

namespace fs = std::filesystem;

constexpr const char* kKnownKinds = "srif, nirvis, mapdata, aligned, suffix, csv";

bool IsImageFile(const fs::path& p) {
  static const std::set<std::string> kExts = {".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp"};
  return kExts.count(ToLower(p.extension().string())) > 0;
}

// Natural order: runs of digits compare by value ("pair2" < "pair10"), the rest by character.
bool NaturalLess(const std::string& a, const std::string& b) {
  size_t i = 0, j = 0;
  while (i < a.size() && j < b.size()) {
    const bool da = std::isdigit(static_cast<unsigned char>(a[i])) != 0;
    const bool db = std::isdigit(static_cast<unsigned char>(b[j])) != 0;
    if (da && db) {
      size_t ie = i, je = j;
      while (ie < a.size() && std::isdigit(static_cast<unsigned char>(a[ie]))) ++ie;
      while (je < b.size() && std::isdigit(static_cast<unsigned char>(b[je]))) ++je;
      std::string na = a.substr(i, ie - i), nb = b.substr(j, je - j);
      na.erase(0, std::min(na.find_first_not_of('0'), na.size() - 1));
      nb.erase(0, std::min(nb.find_first_not_of('0'), nb.size() - 1));
      if (na.size() != nb.size()) return na.size() < nb.size();
      if (na != nb) return na < nb;
      i = ie;
      j = je;
    } else {
      if (a[i] != b[j]) return a[i] < b[j];
      ++i;
      ++j;
    }
  }
  return (a.size() - i) < (b.size() - j) || (i == a.size() && j == b.size() && a < b);
}

// The folder's own name, also for "dir/" and "dir/.".
std::string FolderName(const fs::path& dir) {
  fs::path p = fs::absolute(dir).lexically_normal();
  if (p.filename().empty()) p = p.parent_path();
  return p.filename().string();
}

void RequireFolder(const fs::path& dir, const std::string& spec) {
  std::error_code ec;
  Require(fs::is_directory(dir, ec), spec, ": folder ", dir.string(), " does not exist");
}

// Entries of a folder (files or sub-folders), in natural order of their names.
std::vector<fs::path> ListSorted(const fs::path& dir, bool folders) {
  std::vector<fs::path> out;
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    std::error_code type_ec;
    if (folders ? it->is_directory(type_ec) : it->is_regular_file(type_ec)) out.push_back(it->path());
  }
  if (ec) Fail("cannot list folder ", dir.string(), ": ", ec.message());
  std::sort(out.begin(), out.end(), [](const fs::path& a, const fs::path& b) {
    return NaturalLess(a.filename().string(), b.filename().string());
  });
  return out;
}

// Parses a whole field (spaces around it allowed) as a double; false on anything left over.
bool ParseNumber(const std::string& text, double* value) { return ParseDouble(Trim(text), value); }

Homography CheckedHomography(const Homography& h, const std::string& where) {
  Require(IsFinite(h), where, ": the homography is non-finite or singular");
  return h;
}

Homography FromRowMajor(const std::vector<double>& v, const std::string& where) {
  return CheckedHomography(Homography(v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8]), where);
}

Homography ReadHomography3x3(const fs::path& path) { return ReadHomographyText(path.string()); }

// The 2x3 affine of SRIF (pixel-corner coordinates, see the top of this file), to 0-based pixels.
Homography ReadSrifAffine(const fs::path& path) {
  const std::vector<double> v = ReadGroundTruthNumbers(path.string(), 6);
  const Homography stored =
      CheckedHomography(Homography(v[0], v[1], v[2], v[3], v[4], v[5], 0, 0, 1), path.string());
  return CheckedHomography(FromPixelCorners(stored), path.string());
}

// Numbered files of one folder: index -> path, for names matching `pattern` whose first group is
// the index. Two images with the same index and role (e.g. pair3_1.jpg and pair3_1.png) are an error.
std::map<long, fs::path> Numbered(const std::vector<fs::path>& files, const std::regex& pattern,
                                  bool images) {
  std::map<long, fs::path> out;
  for (const auto& f : files) {
    std::smatch m;
    const std::string name = f.filename().string();
    if (!std::regex_match(name, m, pattern)) continue;
    if (images && !IsImageFile(f)) continue;
    const long index = std::stol(m[1].str());
    auto [it, inserted] = out.emplace(index, f);
    Require(inserted, "ambiguous files ", it->second.string(), " and ", f.string());
  }
  return out;
}

// Joins the numbered sources, references and ground-truth files of one folder; every index seen
// anywhere must have all three. `read_gt` converts a ground-truth file into H_1_from_0.
template <typename ReadGt>
void JoinNumbered(const fs::path& dir, const std::string& prefix, const std::map<long, fs::path>& sources,
                  const std::map<long, fs::path>& references, const std::map<long, fs::path>& gts,
                  const std::string& source_pattern, const std::string& reference_pattern,
                  const std::string& gt_pattern, ReadGt read_gt, std::vector<ImagePair>* pairs) {
  std::set<long> indices;
  for (const auto* m : {&sources, &references, &gts})
    for (const auto& kv : *m) indices.insert(kv.first);
  // "pair{}_2.<image>" with the index filled in, to name what is missing.
  auto expected = [&](const std::string& pattern, long index) {
    std::string s = pattern;
    s.replace(s.find("{}"), 2, std::to_string(index));
    return (dir / s).string();
  };
  for (long i : indices) {
    const auto s = sources.find(i), r = references.find(i), g = gts.find(i);
    const fs::path& seen = s != sources.end() ? s->second : r != references.end() ? r->second : g->second;
    Require(s != sources.end(), expected(source_pattern, i), " is missing (", seen.string(), " exists)");
    Require(r != references.end(), expected(reference_pattern, i), " is missing (", seen.string(),
            " exists)");
    Require(g != gts.end(), "ground truth file ", expected(gt_pattern, i), " is missing for ", seen.string());
    ImagePair pair;
    pair.name = prefix + "/pair" + std::to_string(i);
    pair.path0 = s->second.string();
    pair.path1 = r->second.string();
    pair.H_1_from_0 = read_gt(g->second);
    pairs->push_back(pair);
  }
}

void ReadSrif(const fs::path& dir, const std::string& spec, Dataset* ds) {
  RequireFolder(dir, spec);
  const auto files = ListSorted(dir, false);
  JoinNumbered(dir, FolderName(dir), Numbered(files, std::regex(R"(pair(\d{1,9})_1\.\w+)"), true),
               Numbered(files, std::regex(R"(pair(\d{1,9})_2\.\w+)"), true),
               Numbered(files, std::regex(R"(gt_(\d{1,9})\.txt)"), false), "pair{}_1.<image>",
               "pair{}_2.<image>", "gt_{}.txt", ReadSrifAffine, &ds->pairs);
}

bool ReadNirvisScene(const fs::path& dir, std::vector<ImagePair>* pairs) {
  const auto files = ListSorted(dir, false);
  const auto vis = Numbered(files, std::regex(R"(VIS_(\d{1,9})\.\w+)"), true);
  const auto nir = Numbered(files, std::regex(R"(NIR_TF_(\d{1,9})\.\w+)"), true);
  const auto gts = Numbered(files, std::regex(R"(GT_(\d{1,9})\.txt)"), false);
  if (vis.empty() && nir.empty() && gts.empty()) return false;
  JoinNumbered(dir, FolderName(dir), vis, nir, gts, "VIS_{}.<image>", "NIR_TF_{}.<image>", "GT_{}.txt",
               ReadHomography3x3, pairs);
  return true;
}

void ReadNirvis(const fs::path& dir, const std::string& spec, Dataset* ds) {
  RequireFolder(dir, spec);
  if (ReadNirvisScene(dir, &ds->pairs)) return;
  for (const auto& scene : ListSorted(dir, true)) ReadNirvisScene(scene, &ds->pairs);
}

// The single image `stem`.<image ext> in `dir`, if any.
std::optional<fs::path> FindImage(const std::vector<fs::path>& files, const std::string& stem) {
  std::optional<fs::path> found;
  for (const auto& f : files) {
    if (f.stem().string() != stem || !IsImageFile(f)) continue;
    Require(!found, "ambiguous files ", found ? found->string() : "", " and ", f.string());
    found = f;
  }
  return found;
}

void ReadMapdata(const fs::path& dir, const std::string& spec, Dataset* ds) {
  RequireFolder(dir, spec);
  for (const auto& group : ListSorted(dir, true)) {
    for (const auto& item : ListSorted(group, true)) {
      const auto files = ListSorted(item, false);
      const auto left = FindImage(files, "L"), right = FindImage(files, "R");
      if (!left && !right) continue;
      Require(left.has_value(), (item / "L.<image>").string(), " is missing (", right ? right->string() : "",
              " exists)");
      Require(right.has_value(), (item / "R.<image>").string(), " is missing (", left->string(), " exists)");
      ImagePair pair;
      pair.name = group.filename().string() + "/" + item.filename().string();
      pair.path0 = left->string();
      pair.path1 = right->string();
      // An absent H_R_from_L.txt means the pair is aligned: identity ground truth.
      const fs::path gt = item / "H_R_from_L.txt";
      std::error_code ec;
      if (fs::exists(gt, ec)) pair.H_1_from_0 = ReadHomography3x3(gt);
      ds->pairs.push_back(pair);
    }
  }
}

void ReadAligned(const std::string& path, const std::string& spec, Dataset* ds) {
  const auto dirs = Split(path, ',');
  Require(dirs.size() == 2, spec, ": expected aligned:DIR0,DIR1");
  const fs::path dir0 = dirs[0], dir1 = dirs[1];
  RequireFolder(dir0, spec);
  RequireFolder(dir1, spec);
  std::set<std::string> names1;
  for (const auto& f : ListSorted(dir1, false))
    if (IsImageFile(f)) names1.insert(f.filename().string());
  for (const auto& f : ListSorted(dir0, false)) {
    const std::string name = f.filename().string();
    if (!IsImageFile(f) || names1.count(name) == 0) continue;  // images in one folder only are skipped
    ImagePair pair;
    pair.name = name;
    pair.path0 = f.string();
    pair.path1 = (dir1 / name).string();
    ds->pairs.push_back(pair);
  }
  Require(!ds->pairs.empty(), spec, ": no file name is present in both ", dir0.string(), " and ",
          dir1.string());
}

bool EndsWith(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

void ReadSuffix(const std::string& path, const std::string& spec, Dataset* ds) {
  const auto parts = Split(path, ',');
  Require(parts.size() == 3, spec, ": expected suffix:DIR,SUF0,SUF1");
  const fs::path dir = parts[0];
  const std::string suf0 = parts[1], suf1 = parts[2];
  Require(suf0 != suf1, spec, ": the two suffixes must differ");
  RequireFolder(dir, spec);
  std::vector<fs::path> images;
  for (const auto& f : ListSorted(dir, false))
    if (IsImageFile(f)) images.push_back(f);
  // The role of a file: 0 or 1 by its suffix (the longer suffix wins when both match), -1 if none.
  auto role = [&](const std::string& stem) {
    const bool e0 = EndsWith(stem, suf0), e1 = EndsWith(stem, suf1);
    if (e0 && e1) return suf0.size() > suf1.size() ? 0 : 1;
    return e0 ? 0 : e1 ? 1 : -1;
  };
  for (const auto& f : images) {
    const std::string stem = f.stem().string();
    const int r = role(stem);
    if (r < 0) continue;
    const std::string base = stem.substr(0, stem.size() - (r == 0 ? suf0 : suf1).size());
    const std::string partner_stem = base + (r == 0 ? suf1 : suf0);
    const auto partner = FindImage(images, partner_stem);
    Require(partner && role(partner_stem) != r, (dir / (partner_stem + ".<image>")).string(), " is missing (",
            f.string(), " exists)");
    if (r == 1) continue;  // each pair is added once, from its source image
    ImagePair pair;
    pair.name = base;
    pair.path0 = f.string();
    pair.path1 = partner->string();
    ds->pairs.push_back(pair);
  }
}

void ReadCsv(const fs::path& file, const std::string& spec, Dataset* ds) {
  std::ifstream in(file);
  Require(in.good(), spec, ": cannot read CSV file ", file.string());
  const fs::path base = file.parent_path();
  auto resolve = [&](const std::string& p) { return fs::path(p).is_relative() ? (base / p).string() : p; };
  std::set<std::string> names;
  bool first_row = true;
  int line_number = 0;
  for (std::string line; std::getline(in, line);) {
    ++line_number;
    const std::string trimmed = Trim(line);
    if (trimmed.empty() || trimmed[0] == '#') continue;
    std::vector<std::string> fields = Split(trimmed, ',');
    for (auto& f : fields) f = Trim(f);
    const std::string where = file.string() + ":" + std::to_string(line_number);
    if (first_row && fields[0] == "image0") {  // optional header
      first_row = false;
      continue;
    }
    first_row = false;
    Require(fields.size() == 2 || fields.size() == 11, where, ": expected 2 or 11 fields, found ",
            fields.size());
    Require(!fields[0].empty() && !fields[1].empty(), where, ": empty image path");
    ImagePair pair;
    pair.name = fields[0];
    if (!names.insert(pair.name).second) pair.name += "@" + std::to_string(line_number);
    pair.path0 = resolve(fields[0]);
    pair.path1 = resolve(fields[1]);
    for (const auto* p : {&pair.path0, &pair.path1}) {
      std::error_code ec;
      Require(!fs::is_directory(*p, ec), where, ": image ", *p, " is a folder, not an image file");
      Require(fs::is_regular_file(*p, ec), where, ": image ", *p, " does not exist");
    }
    if (fields.size() == 11) {
      std::vector<double> v(9);
      for (int i = 0; i < 9; ++i)
        Require(ParseNumber(fields[2 + i], &v[i]), where, ": field ", 3 + i, " ('", fields[2 + i],
                "') is not a number");
      pair.H_1_from_0 = FromRowMajor(v, where);
    }  // else an aligned pair, like mapdata's without an H file
    ds->pairs.push_back(pair);
  }
}

}  // namespace

Dataset OpenDataset(const std::string& spec) {
  const auto colon = spec.find(':');
  Require(colon != std::string::npos, "dataset spec '", spec,
          "' has no KIND: prefix (known kinds: ", kKnownKinds, ")");
  Dataset ds;
  ds.kind = spec.substr(0, colon);
  ds.root = spec.substr(colon + 1);
  Require(!ds.root.empty(), "dataset spec '", spec, "' has no path after '", ds.kind, ":'");
  if (ds.kind == "srif") {
    ReadSrif(ds.root, spec, &ds);
  } else if (ds.kind == "nirvis") {
    ReadNirvis(ds.root, spec, &ds);
  } else if (ds.kind == "mapdata") {
    ReadMapdata(ds.root, spec, &ds);
  } else if (ds.kind == "aligned") {
    ReadAligned(ds.root, spec, &ds);
  } else if (ds.kind == "suffix") {
    ReadSuffix(ds.root, spec, &ds);
  } else if (ds.kind == "csv") {
    ReadCsv(ds.root, spec, &ds);
  } else {
    Fail("dataset spec '", spec, "': unknown kind '", ds.kind, "' (known kinds: ", kKnownKinds, ")");
  }
  Require(!ds.pairs.empty(), "dataset spec '", spec, "': no pairs found");
  return ds;
}

Dataset SelectPairs(const Dataset& dataset, const std::string& ranges) {
  const long n = static_cast<long>(dataset.pairs.size());
  auto fail = [&](const std::string& why) {
    Fail("pair selection '", ranges, "': ", why, "; the dataset has ", n, " pairs (positions 1-", n, ")");
  };
  // A positive integer, digits only.
  auto parse = [&](const std::string& text) {
    const std::string t = Trim(text);
    if (t.empty() || t.size() > 9 ||
        !std::all_of(t.begin(), t.end(), [](char c) { return std::isdigit(static_cast<unsigned char>(c)); }))
      fail("'" + text + "' is not a position or A-B range");
    return std::stol(t);
  };
  std::vector<bool> keep(dataset.pairs.size(), false);
  for (const std::string& item : Split(ranges, ',')) {
    const auto dash = item.find('-');
    const long a = parse(item.substr(0, dash));
    const long b = dash == std::string::npos ? a : parse(item.substr(dash + 1));
    if (a > b) fail("range '" + Trim(item) + "' is reversed");
    if (a < 1 || b > n) fail("'" + Trim(item) + "' is out of range");
    for (long i = a; i <= b; ++i) keep[i - 1] = true;
  }
  Dataset out;
  out.kind = dataset.kind;
  out.root = dataset.root;
  for (size_t i = 0; i < keep.size(); ++i)
    if (keep[i]) out.pairs.push_back(dataset.pairs[i]);
  return out;
}

}  // namespace mapglue
