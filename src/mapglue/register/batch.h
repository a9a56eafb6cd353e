// Registering sources to one REF and writing each one's files: what `mapglue register` does per
// source, and the Python module's register() and mapglue.distributed with it.
#pragma once

#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <vector>

#include "mapglue/io/raster.h"
#include "mapglue/register/register.h"

namespace mapglue {

// REF as a registration reads it: the file exists and GDAL opens it. Returns its georeferencing
// (invalid when it has none); throws Error naming REF otherwise.
Georeference CheckRegisterReference(const std::string& ref);

// The files a registration can write besides report.json (always written): georef.tif, gcps.vrt,
// gcps.points, overlay.png, matches.png.
const std::vector<std::string>& RegisterOutputNames();

// The files to write for `spec`: "auto" (all of them, less georef.tif and gcps.vrt when REF has no
// georeferencing) or a comma-separated subset. Throws Error naming an unknown file, or a
// georeferenced one asked of a REF (`ref`, for the message) without georeferencing.
std::set<std::string> ResolveRegisterOutputs(const std::string& spec, bool ref_georeferenced, const std::string& ref);

// The output folder of each source: `out` itself for one source, out/<stem> for several (a
// repeated stem gets _2, _3, ...).
std::vector<std::string> RegisterOutputDirs(const std::string& out, const std::vector<std::string>& sources);

// The report.json in `dir` when it records a successful registration of `src` against `ref`;
// null otherwise (missing, unreadable, failed, or another pair).
nlohmann::json PreviousRegistration(const std::string& dir, const std::string& src, const std::string& ref);

struct SourceOutputs {
  std::set<std::string> files;  // ResolveRegisterOutputs
  bool draw_outliers = false;   // matches.png shows the coarse match's outliers too
};

struct SourceRegistration {
  nlohmann::json report;  // report.json as written
  bool raised = false;    // the registration threw (report["failure"] is the message, naming the file)
  std::vector<std::string> warnings;
};

// Registers `src` to `ref` with `registrar` and writes into `dir` (created) the files asked and
// then report.json, each atomically; an earlier report.json there is removed first, so a stop
// midway never leaves a report that claims files it did not write. A failure, an exception
// included, is a report with success false and its reason: one source never stops a batch.
SourceRegistration RegisterSource(Registrar& registrar, const std::string& src, const std::string& ref,
                                  const std::string& dir, const SourceOutputs& outputs,
                                  const RegisterProgress& progress = {});

// One line of summary.csv: a source, its output folder and its report.
struct SummaryRow {
  std::string src, dir;
  nlohmann::json report;
};

// Writes OUT/summary.csv, atomically: src,out,success,inliers,rms_px,rms_map,seconds,reason.
void WriteRegisterSummary(const std::string& out, const std::vector<SummaryRow>& rows);

}  // namespace mapglue
