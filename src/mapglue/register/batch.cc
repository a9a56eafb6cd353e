#include "mapglue/register/batch.h"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>

#include "mapglue/annotate/coarse.h"
#include "mapglue/core/error.h"
#include "mapglue/core/files.h"
#include "mapglue/core/text.h"
#include "mapglue/io/image.h"
#include "mapglue/register/georef_output.h"
#include "mapglue/viz/draw.h"

namespace mapglue {

namespace fs = std::filesystem;

namespace {

const std::set<std::string> kGeorefOutputs = {"georef.tif", "gcps.vrt"};

std::string CsvField(const std::string& s) {
  if (s.find_first_of(",\"\n") == std::string::npos) return s;
  std::string q = "\"";
  for (char c : s) q += c == '"' ? std::string("\"\"") : std::string(1, c == '\n' ? ' ' : c);
  return q + "\"";
}

void WriteFiles(const RegisterResult& r, const fs::path& dir, const SourceOutputs& outputs) {
  const std::set<std::string>& wanted = outputs.files;
  const MatchResult& c = r.coarse;
  if (wanted.count("matches.png") && !c.matched0.rgb.empty())
    SaveImage((dir / "matches.png").string(),
              DrawMatches(c.matched0.rgb, c.matched1.rgb, c.registration.points0, c.registration.points1,
                          c.registration.homography.inliers, outputs.draw_outliers));
  if (!r.success) return;
  std::vector<cv::Point2d> src_points, ref_points, residuals;
  std::vector<ControlPoint> control;
  for (const auto& p : r.points) {
    if (!p.inlier) continue;
    src_points.push_back(p.src);
    ref_points.push_back(p.ref);
    residuals.push_back(p.residual);
    control.push_back({p.src, p.ref, 0});
  }
  if (wanted.count("overlay.png")) {
    const Homography h = c.matched1.from_original * r.fit.model.Approximation() * Invert(c.matched0.from_original);
    SaveImage((dir / "overlay.png").string(), CheckerboardOverlay(c.matched0.rgb, c.matched1.rgb, h));
  }
  if (wanted.count("gcps.points"))
    WriteTextAtomically((dir / "gcps.points").string(),
                        QgisPointsText(control, r.ref_georef.geotransform, r.ref_georef.wkt, residuals));
  if (wanted.count("gcps.vrt")) WriteGcpVrt(r.src, src_points, ref_points, r.ref_georef, (dir / "gcps.vrt").string());
  if (wanted.count("georef.tif")) WriteGeorefTiff(r.src, r.fit.model, r.ref_georef, (dir / "georef.tif").string());
}

}  // namespace

Georeference CheckRegisterReference(const std::string& ref) {
  Require(fs::exists(ref), ref, ": no such file");
  RasterSize(ref);  // throws naming REF when GDAL cannot read it
  return ReadGeoreference(ref);
}

const std::vector<std::string>& RegisterOutputNames() {
  static const std::vector<std::string> names = {"georef.tif", "gcps.vrt", "gcps.points", "overlay.png",
                                                 "matches.png"};
  return names;
}

std::set<std::string> ResolveRegisterOutputs(const std::string& spec, bool ref_georeferenced, const std::string& ref) {
  const std::vector<std::string>& names = RegisterOutputNames();
  std::set<std::string> wanted;
  if (Trim(spec) == "auto") {
    for (const auto& o : names)
      if (ref_georeferenced || !kGeorefOutputs.count(o)) wanted.insert(o);
    return wanted;
  }
  for (std::string o : Split(spec, ',')) {
    o = Trim(o);
    if (o.empty() || o == "report.json") continue;  // always written
    Require(std::find(names.begin(), names.end(), o) != names.end(), "outputs: unknown output '", o,
            "' (expected georef.tif, gcps.vrt, gcps.points, overlay.png, matches.png or auto)");
    Require(ref_georeferenced || !kGeorefOutputs.count(o), "outputs: ", o, " needs a georeferenced REF, but ", ref,
            " has no geotransform (no GeoTIFF tags or world file); register still works in REF pixels without ", o);
    wanted.insert(o);
  }
  return wanted;
}

std::vector<std::string> RegisterOutputDirs(const std::string& out, const std::vector<std::string>& sources) {
  if (sources.size() == 1) return {out};
  std::vector<std::string> dirs;
  std::map<std::string, int> seen;
  for (const auto& s : sources) {
    std::string stem = fs::path(s).stem().string();
    if (stem.empty()) stem = "src";
    const int k = ++seen[stem];
    dirs.push_back((fs::path(out) / (k == 1 ? stem : stem + "_" + std::to_string(k))).string());
  }
  return dirs;
}

nlohmann::json PreviousRegistration(const std::string& dir, const std::string& src, const std::string& ref) {
  std::ifstream in(fs::path(dir) / "report.json");
  if (!in) return nullptr;
  try {
    nlohmann::json j = nlohmann::json::parse(in);
    if (j.value("success", false) && j.value("src", "") == src && j.value("ref", "") == ref) return j;
  } catch (const nlohmann::json::exception&) {
  }
  return nullptr;
}

SourceRegistration RegisterSource(Registrar& registrar, const std::string& src, const std::string& ref,
                                  const std::string& dir, const SourceOutputs& outputs,
                                  const RegisterProgress& progress) {
  SourceRegistration out;
  try {
    fs::create_directories(dir);
    fs::remove(fs::path(dir) / "report.json");
    for (const std::string& name : RegisterOutputNames()) RemoveStaleTemporaries((fs::path(dir) / name).string());
    RemoveStaleTemporaries((fs::path(dir) / "report.json").string());
    const RegisterResult r = registrar.Register(src, ref, progress);
    out.warnings = r.warnings;
    WriteFiles(r, dir, outputs);
    out.report = RegisterReportJson(r);
  } catch (const std::exception& e) {  // Error, and anything else: one source does not stop a batch
    out.raised = true;
    out.report = {{"src", src}, {"ref", ref}, {"success", false}, {"failure", e.what()}};
  }
  WriteTextAtomically((fs::path(dir) / "report.json").string(), out.report.dump(2) + "\n");
  return out;
}

void WriteRegisterSummary(const std::string& out, const std::vector<SummaryRow>& rows) {
  std::ostringstream csv;
  csv << "src,out,success,inliers,rms_px,rms_map,seconds,reason\n";
  for (const SummaryRow& r : rows) {
    const nlohmann::json& j = r.report;
    csv << CsvField(r.src) << "," << CsvField(r.dir) << "," << (j.value("success", false) ? 1 : 0) << ","
        << j.value("num_inliers", 0) << "," << j.value("rms_px", 0.0) << ","
        << (j.contains("rms_map") ? std::to_string(j["rms_map"].get<double>()) : "") << ","
        << (j.contains("seconds") ? j["seconds"].value("total", 0.0) : 0.0) << ","
        << CsvField(j.value("failure", "")) << "\n";
  }
  WriteTextAtomically((fs::path(out) / "summary.csv").string(), csv.str());
}

}  // namespace mapglue
