// The module's registration to a georeferenced reference (`mapglue register`): a Registrar that
// keeps its model and REF's features between sources, and the batch helpers the Python side
// (mapglue/__init__.py, mapglue/distributed.py) composes as the CLI does.
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <string>

#include "mapglue/core/error.h"
#include "mapglue/register/batch.h"
#include "module_util.h"

namespace py = pybind11;

namespace mapglue::python {
namespace {

// Keyword options onto MatchOptions and RegisterOptions, by the CLI's option names (underscores).
struct RegistrarOptions {
  MatchOptions match;
  RegisterOptions options;
  bool draw_outliers = false;

  explicit RegistrarOptions(const py::kwargs& kwargs) {
    using Set = std::function<void(const py::handle&)>;
    const auto path = [](std::string* to) { return Set([to](const py::handle& v) { *to = PathOf(v); }); };
    const std::map<std::string, Set> setters = {
        {"method", [&](const py::handle& v) { match.method = v.cast<std::string>(); }},
        {"model", path(&match.model.weights)},
        {"semantic", path(&match.model.semantic_weights)},
        {"max_keypoints", [&](const py::handle& v) { match.model.max_keypoints = v.cast<int>(); }},
        {"device", [&](const py::handle& v) { match.model.device = v.cast<std::string>(); }},
        {"precision", [&](const py::handle& v) { match.model.precision = v.cast<std::string>(); }},
        {"threads", [&](const py::handle& v) { match.threads = v.cast<int>(); }},
        {"rotations", [&](const py::handle& v) { match.rotations = v.is_none() ? -1 : v.cast<int>(); }},
        {"transform", [&](const py::handle& v) { options.transform = v.cast<std::string>(); }},
        {"fine", [&](const py::handle& v) { options.fine = v.cast<bool>(); }},
        {"tile_size", [&](const py::handle& v) { options.tile_size = v.cast<int>(); }},
        {"max_tiles", [&](const py::handle& v) { options.max_tiles = v.cast<int>(); }},
        {"min_tile_cover", [&](const py::handle& v) { options.min_tile_cover = v.cast<double>(); }},
        {"tile_margin", [&](const py::handle& v) { options.tile_margin = v.cast<double>(); }},
        {"max_tile_shift", [&](const py::handle& v) { options.max_tile_shift = v.cast<double>(); }},
        {"grid", [&](const py::handle& v) { options.grid = v.cast<int>(); }},
        {"gcp_threshold", [&](const py::handle& v) { options.gcp_threshold = v.cast<double>(); }},
        {"coarse_side", [&](const py::handle& v) { options.coarse_side = v.cast<int>(); }},
        {"coarse_levels", [&](const py::handle& v) { options.coarse_levels = v.cast<int>(); }},
        {"coarse_windows", [&](const py::handle& v) { options.coarse_windows = v.cast<int>(); }},
        {"search_margin", [&](const py::handle& v) { options.search_margin = v.cast<double>(); }},
        {"georef_scale_tolerance", [&](const py::handle& v) { options.georef_scale_tolerance = v.cast<double>(); }},
        {"scales", [&](const py::handle& v) { options.scales = v.cast<std::vector<double>>(); }},
        {"cache", [&](const py::handle& v) { options.cache_dir = v.is_none() ? "" : PathOf(v); }},
        {"gdal_cache_mb", [&](const py::handle& v) { options.gdal_cache_mb = v.cast<int>(); }},
        {"draw_outliers", [&](const py::handle& v) { draw_outliers = v.cast<bool>(); }},
    };
    for (const auto& [key, value] : kwargs) {
      const std::string name = py::str(key);
      const auto s = setters.find(name);
      if (s == setters.end()) {
        std::string known;
        for (const auto& [k, _] : setters) known += (known.empty() ? "" : ", ") + k;
        throw py::type_error("Registrar: unknown option '" + name + "' (known: " + known + ")");
      }
      try {
        s->second(value);
      } catch (const py::cast_error&) {
        throw py::type_error("Registrar: option '" + name + "' has the wrong type (" +
                             std::string(py::str(py::type::of(value).attr("__name__"))) + ")");
      }
    }
    match.Check();
    options.Check();
  }
};

class PyRegistrar {
 public:
  explicit PyRegistrar(const py::kwargs& kwargs) : settings_(kwargs) {
    py::gil_scoped_release release;
    registrar_ = std::make_unique<Registrar>(settings_.match, settings_.options);
  }

  // One source into `dir`: report.json's content, with "skipped": true when an earlier run's
  // report there already registered it (and force is false).
  py::object Register(const py::object& src, const py::object& ref, const py::object& dir,
                      const std::string& outputs, bool force) {
    const std::string s = PathOf(src), r = PathOf(ref), d = PathOf(dir);
    nlohmann::json report;
    {
      py::gil_scoped_release release;
      if (!force) report = PreviousRegistration(d, s, r);
      if (!report.is_null()) {
        report["skipped"] = true;
      } else {
        if (r != checked_ref_) {  // REF is read once per reference, not once per source
          ref_georeferenced_ = CheckRegisterReference(r).valid();
          checked_ref_ = r;
        }
        SourceOutputs o;
        o.files = ResolveRegisterOutputs(outputs, ref_georeferenced_, r);
        o.draw_outliers = settings_.draw_outliers;
        report = RegisterSource(*registrar_, s, r, d, o).report;
      }
    }
    return FromJson(report);
  }

  py::dict FeatureStats() const {
    const FeatureCacheStats& c = registrar_->ref_feature_stats();
    py::dict d;
    d["computed"] = c.computed, d["memory_hits"] = c.memory_hits, d["disk_hits"] = c.disk_hits;
    return d;
  }

 private:
  RegistrarOptions settings_;
  std::unique_ptr<Registrar> registrar_;
  std::string checked_ref_;  // the last REF CheckRegisterReference accepted, and its georeferencing
  bool ref_georeferenced_ = false;
};

}  // namespace

void AddRegister(py::module_& m) {
  py::class_<PyRegistrar>(m, "Registrar",
                          "Registers sources to a georeferenced reference as `mapglue register` does, keeping its "
                          "model and the reference's features (per window) between sources. Keyword options "
                          "are the CLI's, with underscores: method, model, semantic, max_keypoints, device, "
                          "precision, threads, rotations, transform, fine, tile_size, max_tiles, min_tile_cover, "
                          "tile_margin, max_tile_shift, grid, gcp_threshold, coarse_side, coarse_levels, "
                          "coarse_windows, search_margin, georef_scale_tolerance, scales, cache, gdal_cache_mb, "
                          "draw_outliers.")
      .def(py::init<const py::kwargs&>())
      .def("register", &PyRegistrar::Register, py::arg("src"), py::arg("ref"), py::arg("out"),
           py::arg("outputs") = "auto", py::arg("force") = false,
           "Registers one source into the folder `out` (georef.tif, gcps.vrt, gcps.points, overlay.png, "
           "matches.png as `outputs` says, and report.json); returns the report as a dict. A failed "
           "registration is a report with success False; a REF that cannot be read raises mapglue.Error")
      .def_property_readonly("ref_feature_stats", &PyRegistrar::FeatureStats,
                             "REF feature sets computed, reused from memory and read from the cache folder");
  m.def(
      "check_reference",
      [](const py::object& ref) {
        const std::string r = PathOf(ref);
        py::gil_scoped_release release;
        return CheckRegisterReference(r).valid();
      },
      py::arg("ref"), "Raises mapglue.Error naming REF when it cannot be read; returns whether it is georeferenced");
  m.def(
      "output_dirs",
      [](const py::object& out, const std::vector<py::object>& sources) {
        std::vector<std::string> s;
        for (const auto& o : sources) s.push_back(PathOf(o));
        return RegisterOutputDirs(PathOf(out), s);
      },
      py::arg("out"), py::arg("sources"),
      "The output folder of each source, as `mapglue register` names them: `out` for one, out/<stem> for several");
  m.def(
      "write_summary",
      [](const py::object& out, const std::vector<py::tuple>& rows) {
        std::vector<SummaryRow> summary;
        const py::object dumps = py::module_::import("json").attr("dumps");
        for (const py::tuple& row : rows) {
          if (row.size() != 3) throw py::value_error("write_summary: each row is (src, out, report)");
          summary.push_back(
              {PathOf(row[0]), PathOf(row[1]), nlohmann::json::parse(py::str(dumps(row[2])).cast<std::string>())});
        }
        const std::string o = PathOf(out);
        py::gil_scoped_release release;
        WriteRegisterSummary(o, summary);
      },
      py::arg("out"), py::arg("rows"),
      "Writes OUT/summary.csv as `mapglue register` does, atomically, from (src, folder, report dict) rows");
}

}  // namespace mapglue::python
