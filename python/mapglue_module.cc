// The `mapglue` Python module: the library's ImageMatcher, feature extraction, image loading and
// the benchmark, with NumPy arrays in and out. Arrays are H x W or H x W x C (C = 1-4, RGB(A)
// order), uint8, uint16 or float32; points are float32 [N, 2] in the input images' pixels.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <dlfcn.h>

#include <cstring>
#include <filesystem>
#include <memory>
#include <new>
#include <optional>
#include <opencv2/core.hpp>
#include <string>
#include <vector>

#include "mapglue/core/error.h"
#include "mapglue/core/runtime.h"
#include "mapglue/core/text.h"
#include "mapglue/data/dataset.h"
#include "mapglue/eval/benchmark.h"
#include "mapglue/mapglue.h"
#include "mapglue_build_info.h"
#include "module_util.h"

namespace py = pybind11;

namespace mapglue::python {
namespace {

// A NumPy image as an Image (8-bit RGB), copied with its strides (any memory layout).
Image ImageFromArray(const py::handle& object, const char* name) {
  if (!py::isinstance<py::array>(object))
    throw py::type_error(std::string(name) + ": expected a NumPy array or a path, got " +
                         std::string(py::str(py::type::of(object).attr("__name__"))));
  const py::array a = py::reinterpret_borrow<py::array>(object);
  int depth = -1;
  if (a.dtype().is(py::dtype::of<uint8_t>())) depth = CV_8U;
  if (a.dtype().is(py::dtype::of<uint16_t>())) depth = CV_16U;
  if (a.dtype().is(py::dtype::of<float>())) depth = CV_32F;
  if (depth < 0)
    throw py::type_error(std::string(name) + ": unsupported dtype " + std::string(py::str(a.dtype())) +
                         " (supported: uint8, uint16, float32)");
  if (a.ndim() != 2 && a.ndim() != 3)
    throw py::value_error(std::string(name) + ": expected an H x W or H x W x C array, got " +
                          std::to_string(a.ndim()) + " dimensions");
  const int h = int(a.shape(0)), w = int(a.shape(1)), c = a.ndim() == 3 ? int(a.shape(2)) : 1;
  if (c < 1 || c > 4)
    throw py::value_error(std::string(name) + ": expected 1 to 4 channels (gray, gray + alpha, RGB, RGBA), got " +
                          std::to_string(c));
  if (h == 0 || w == 0) throw py::value_error(std::string(name) + ": the image is empty (" +
                                              std::to_string(h) + " x " + std::to_string(w) + ")");
  cv::Mat m(h, w, CV_MAKETYPE(depth, c));
  const size_t item = a.itemsize();
  const auto* base = static_cast<const char*>(a.data());
  const py::ssize_t s0 = a.strides(0), s1 = a.strides(1), s2 = a.ndim() == 3 ? a.strides(2) : 0;
  for (int y = 0; y < h; ++y) {
    char* row = reinterpret_cast<char*>(m.ptr(y));
    for (int x = 0; x < w; ++x)
      for (int k = 0; k < c; ++k)
        std::memcpy(row + (size_t(x) * c + k) * item, base + y * s0 + x * s1 + k * s2, item);
  }
  return ImageFromMat(m, false, name);
}

py::array_t<float> PointsArray(const std::vector<cv::Point2d>& points) {
  py::array_t<float> out({py::ssize_t(points.size()), py::ssize_t(2)});
  auto v = out.mutable_unchecked<2>();
  for (size_t i = 0; i < points.size(); ++i) v(i, 0) = float(points[i].x), v(i, 1) = float(points[i].y);
  return out;
}

py::array MatArray(const cv::Mat& m) {
  CV_Assert(m.isContinuous() && m.channels() == 1);
  const std::vector<py::ssize_t> shape{m.rows, m.cols};
  if (m.depth() == CV_8U) return py::array_t<uint8_t>(shape, m.ptr<uint8_t>());
  cv::Mat f;
  m.convertTo(f, CV_32F);
  return py::array_t<float>(shape, f.ptr<float>());
}

py::dict FeaturesDict(const Features& f) {
  py::dict d;
  std::vector<cv::Point2d> points(f.keypoints.begin(), f.keypoints.end());
  d["keypoints"] = PointsArray(points);
  d["scores"] = py::array_t<float>(py::ssize_t(f.scores.size()), f.scores.data());
  d["descriptors"] = f.descriptors.empty() ? py::array_t<float>(std::vector<py::ssize_t>{0, 0})
                                           : MatArray(f.descriptors);
  if (!f.semantic.empty()) d["semantic"] = MatArray(f.semantic);
  d["image_size"] = py::make_tuple(f.image_size.width, f.image_size.height);
  return d;
}

MatchOptions MakeOptions(const std::string& method, const py::object& model, const py::object& semantic,
                         int max_keypoints, int max_side, const std::string& device, const std::string& precision,
                         std::optional<int> rotations, bool refine, int refine_max_side, double ransac_threshold,
                         int ransac_iterations, double ransac_confidence, const std::string& ransac_sampler,
                         const std::string& ransac_model, double ransac_refit, int min_inliers,
                         double min_verification, double sure_verification, double stop_nfa, int rematch,
                         bool refine_points) {
  MatchOptions o;
  o.method = method;
  if (!model.is_none()) o.model.weights = PathOf(model);
  if (!semantic.is_none()) o.model.semantic_weights = PathOf(semantic);
  o.model.max_keypoints = max_keypoints;
  o.model.device = device;
  o.model.precision = precision;
  o.max_side = max_side;
  o.rotations = rotations.value_or(-1);
  o.refine = refine;
  o.refine_max_side = refine_max_side;
  o.ransac.threshold = ransac_threshold;
  o.ransac.max_iterations = ransac_iterations;
  o.ransac.confidence = ransac_confidence;
  o.ransac.sampler = ransac_sampler;
  o.ransac.model = ransac_model;
  o.ransac.refit_scale = ransac_refit;
  o.verify.min_inliers = min_inliers;
  o.verify.min_score = min_verification;
  o.verify.sure_score = sure_verification;
  o.stop_nfa = stop_nfa;
  o.rematch = rematch;
  o.refine_points = refine_points;
  return o;
}

class PyMatcher {
 public:
  explicit PyMatcher(const MatchOptions& options) {
    py::gil_scoped_release release;
    matcher_ = std::make_unique<ImageMatcher>(options);
  }

  MatchResult Match(const py::object& image0, const py::object& image1) {
    if (IsPath(image0) && IsPath(image1)) {
      const std::string p0 = PathOf(image0), p1 = PathOf(image1);
      py::gil_scoped_release release;
      return matcher_->Match(p0, p1);
    }
    const Image i0 = ToImage(image0, "image0"), i1 = ToImage(image1, "image1");
    py::gil_scoped_release release;
    return matcher_->Match(i0, i1);
  }

  py::dict Extract(const py::object& image) {
    const Image i = ToImage(image, "image");
    Features f;
    {
      py::gil_scoped_release release;
      f = matcher_->Extract(i);
    }
    return FeaturesDict(f);
  }

  const MatchOptions& options() const { return matcher_->options(); }

  static Image ToImage(const py::object& o, const char* name) {
    if (IsPath(o)) {
      const std::string path = PathOf(o);
      py::gil_scoped_release release;
      return LoadImage(path);
    }
    return ImageFromArray(o, name);
  }

 private:
  std::unique_ptr<ImageMatcher> matcher_;
};

py::dict SecondsDict(const MatchSeconds& s) {
  py::dict d;
  d["load"] = s.load, d["extract0"] = s.extract0, d["extract1"] = s.extract1, d["match"] = s.match;
  d["estimate"] = s.estimate, d["refine"] = s.refine, d["total"] = s.total;
  return d;
}

py::array_t<double> HomographyArray(const Homography& h) {
  py::array_t<double> out({3, 3});
  auto v = out.mutable_unchecked<2>();
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) v(r, c) = h(r, c);
  return out;
}

py::object Evaluate(const std::string& dataset_spec, const std::string& method, const std::string& difficulties,
                    int repeats, uint64_t seed, const std::string& pairs, int max_side, int max_keypoints,
                    int rotations, bool refine, const py::object& model, const py::object& semantic,
                    const std::string& device, const std::string& precision) {
  EvalOptions options;
  options.difficulties.clear();
  for (const std::string& d : Split(difficulties, ',')) {
    if (!d.empty()) options.difficulties.push_back(ParseDifficulty(d));
  }
  options.repeats = repeats;
  options.seed = seed;
  options.max_side = max_side;
  options.rotations = rotations;
  options.refine = refine;
  options.progress = false;
  MethodOptions m;
  m.max_keypoints = max_keypoints;
  m.device = device;
  m.precision = precision;
  if (!model.is_none()) m.weights = PathOf(model);
  if (!semantic.is_none()) m.semantic_weights = PathOf(semantic);
  nlohmann::json j;
  {
    py::gil_scoped_release release;
    j = EvaluateMethod(dataset_spec, pairs, method, m, options);
  }
  return FromJson(j);
}

// An installed module finds the installation's weights from its own file's folder; the build
// tree's (which has none there) its checkout's, as the CLI in build/ does, ahead of any installed
// copy elsewhere.
void AddInstalledWeights() {
  Dl_info info;
  if (dladdr(reinterpret_cast<void*>(&AddInstalledWeights), &info) == 0 || info.dli_fname == nullptr) return;
  const std::filesystem::path dir = std::filesystem::path(info.dli_fname).parent_path() / MAPGLUE_PYTHON_TO_WEIGHTS;
  const std::filesystem::path checkout = std::filesystem::path(MAPGLUE_SOURCE_DIR) / "weights";
  std::error_code ec;
  if (std::filesystem::is_directory(dir, ec))
    AddModelSearchDir(dir.lexically_normal().string());
  else if (std::filesystem::is_directory(checkout, ec))
    AddModelSearchDir(checkout.string());
}

}  // namespace
}  // namespace mapglue::python

PYBIND11_MODULE(_core, m) {
  using namespace mapglue;
  using namespace mapglue::python;
  m.doc() = "MapGlue: multimodal image matching (C++ library bindings)";
  m.attr("__version__") = MAPGLUE_MODULE_VERSION;
  AddInstalledWeights();
  InitRuntime();  // the threads and arithmetic settings of the CLI, so results are the same

  static py::exception<Error> error(m, "Error");
  // Every library failure (and OpenCV's or libtorch's) is a mapglue.Error with its message;
  // Python's own exceptions and the argument errors raised here pass through.
  py::register_exception_translator([](std::exception_ptr p) {
    try {
      if (p) std::rethrow_exception(p);
    } catch (const py::error_already_set&) {
      throw;
    } catch (const py::builtin_exception&) {
      throw;
    } catch (const std::bad_alloc&) {
      throw;
    } catch (const std::exception& e) {
      error(e.what());
    }
  });

  const MatchOptions d;
  py::class_<MatchResult>(m, "MatchResult", "A registration, in the input images' pixels")
      .def_property_readonly("H", [](const MatchResult& r) { return HomographyArray(r.H); },
                             "3 x 3 float64 homography H_1_from_0 (image0 pixels to image1 pixels)")
      .def_property_readonly("points0", [](const MatchResult& r) { return PointsArray(r.points0); },
                             "[M, 2] float32 matched keypoints in image0")
      .def_property_readonly("points1", [](const MatchResult& r) { return PointsArray(r.points1); },
                             "[M, 2] float32 matched keypoints in image1")
      .def_property_readonly("scores",
                             [](const MatchResult& r) {
                               return py::array_t<float>(py::ssize_t(r.scores.size()), r.scores.data());
                             },
                             "[M] float32 match confidences")
      .def_property_readonly("inliers",
                             [](const MatchResult& r) {
                               py::array_t<bool> out(py::ssize_t(r.inliers.size()));
                               auto v = out.mutable_unchecked<1>();
                               for (size_t i = 0; i < r.inliers.size(); ++i) v(i) = r.inliers[i] != 0;
                               return out;
                             },
                             "[M] bool, True for the inliers of H")
      .def_readonly("success", &MatchResult::success)
      .def_readonly("failure", &MatchResult::failure)
      .def_readonly("num_inliers", &MatchResult::num_inliers)
      .def_readonly("verification_score", &MatchResult::verification_score)
      .def_readonly("method", &MatchResult::method)
      .def_property_readonly("seconds", [](const MatchResult& r) { return SecondsDict(r.seconds); })
      .def("to_json", [](const MatchResult& r) { return ToJson(r).dump(2); },
           "The result as `mapglue match` writes result.json")
      .def("__repr__", [](const MatchResult& r) {
        return "<mapglue.MatchResult " + r.method + ": " + std::to_string(r.points0.size()) + " matches, " +
               std::to_string(r.num_inliers) + " inliers, " + (r.success ? "success" : "failure") + ">";
      });

  // Matcher() and extract() take the same keyword arguments, with `mapglue match`'s defaults.
  auto option_args = [&d](auto&&... extra) {
    return std::make_tuple(extra..., py::arg("method") = d.method, py::arg("model") = py::none(),
                           py::arg("semantic") = py::none(), py::arg("max_keypoints") = d.model.max_keypoints,
                           py::arg("max_side") = d.max_side, py::arg("device") = d.model.device,
                           py::arg("precision") = d.model.precision, py::arg("rotations") = py::none(),
                           py::arg("refine") = d.refine, py::arg("refine_max_side") = d.refine_max_side,
                           py::arg("ransac_threshold") = d.ransac.threshold,
                           py::arg("ransac_iterations") = d.ransac.max_iterations,
                           py::arg("ransac_confidence") = d.ransac.confidence,
                           py::arg("ransac_sampler") = d.ransac.sampler,
                           py::arg("ransac_model") = d.ransac.model, py::arg("ransac_refit") = d.ransac.refit_scale,
                           py::arg("min_inliers") = d.verify.min_inliers,
                           py::arg("min_verification") = d.verify.min_score,
                           py::arg("sure_verification") = d.verify.sure_score, py::arg("stop_nfa") = d.stop_nfa,
                           py::arg("rematch") = d.rematch, py::arg("refine_points") = d.refine_points);
  };
  auto define = [](auto& scope, const char* name, auto&& f, const char* doc, auto args) {
    std::apply([&](auto&&... a) { scope.def(name, f, doc, a...); }, args);
  };

  py::class_<PyMatcher> matcher(m, "Matcher",
                                "Builds a method once (loading its model), then matches pairs. The defaults are "
                                "`mapglue match`'s (rotations None: 8 for learned methods, 1 for classical ones).");
  std::apply(
      [&](auto&&... a) {
        matcher.def(py::init([](const std::string& method, const py::object& model, const py::object& semantic,
                                int max_keypoints, int max_side, const std::string& device,
                                const std::string& precision, std::optional<int> rotations, bool refine, int refine_max_side,
                                double ransac_threshold, int ransac_iterations, double ransac_confidence,
                                const std::string& ransac_sampler, const std::string& ransac_model, double ransac_refit,
                                int min_inliers, double min_verification, double sure_verification, double stop_nfa,
                                int rematch, bool refine_points) {
                      return std::make_unique<PyMatcher>(MakeOptions(
                          method, model, semantic, max_keypoints, max_side, device, precision, rotations, refine,
                          refine_max_side, ransac_threshold, ransac_iterations, ransac_confidence, ransac_sampler,
                          ransac_model, ransac_refit, min_inliers, min_verification, sure_verification, stop_nfa,
                          rematch, refine_points));
                    }),
                    a...);
      },
      option_args());
  matcher
      .def("match", &PyMatcher::Match, py::arg("image0"), py::arg("image1"),
           "Registers image0 to image1 (NumPy arrays or paths); returns a MatchResult")
      .def("extract", &PyMatcher::Extract, py::arg("image"),
           "The method's features of one image (array or path): a dict of keypoints [N, 2], scores [N], "
           "descriptors [N, D] (and semantic [N, 256]) in the image's pixels")
      .def_property_readonly("method", [](const PyMatcher& p) { return p.options().method; })
      .def_property_readonly("options", [](const PyMatcher& p) {
        MatchResult empty;
        empty.options = p.options();
        return FromJson(ToJson(empty)["options"]);
      });

  define(m, "extract",
         [](const py::object& image, const std::string& method, const py::object& model, const py::object& semantic,
            int max_keypoints, int max_side, const std::string& device, const std::string& precision,
            std::optional<int> rotations, bool refine, int refine_max_side, double ransac_threshold, int ransac_iterations,
            double ransac_confidence, const std::string& ransac_sampler, const std::string& ransac_model,
            double ransac_refit, int min_inliers, double min_verification, double sure_verification, double stop_nfa,
            int rematch, bool refine_points) {
           PyMatcher p(MakeOptions(method, model, semantic, max_keypoints, max_side, device, precision, rotations,
                                   refine, refine_max_side, ransac_threshold, ransac_iterations, ransac_confidence,
                                   ransac_sampler, ransac_model, ransac_refit, min_inliers, min_verification,
                                   sure_verification, stop_nfa, rematch, refine_points));
           return p.Extract(image);
         },
         "Features of one image (array or path) with a method: a dict of NumPy arrays (Matcher.extract)",
         option_args(py::arg("image")));

  m.def(
      "load_image",
      [](const py::object& path, int max_side) {
        LoadOptions o;
        o.max_side = max_side;
        const std::string p = PathOf(path);
        Image image;
        {
          py::gil_scoped_release release;
          image = LoadImage(p, o);
        }
        const cv::Mat& rgb = image.rgb.isContinuous() ? image.rgb : image.rgb.clone();
        return py::array_t<uint8_t>({py::ssize_t(rgb.rows), py::ssize_t(rgb.cols), py::ssize_t(3)}, rgb.ptr<uint8_t>());
      },
      py::arg("path"), py::arg("max_side") = 0,
      "Loads an image file as the library does (8/16-bit, 1-4 bands, GeoTIFF): H x W x 3 uint8, RGB; "
      "max_side > 0 scales it down to that longer side");

  m.def(
      "save_image",
      [](const py::object& path, const py::object& image) {
        const std::string p = PathOf(path);
        const Image i = ImageFromArray(image, "image");
        py::gil_scoped_release release;
        SaveImage(p, i.rgb);
      },
      py::arg("path"), py::arg("image"),
      "Writes an image array (as Matcher.match takes them) to a file whose extension names the format "
      "(.png, .jpg, .tif), atomically");

  const EvalOptions e;
  m.def("evaluate", &Evaluate, py::arg("dataset"), py::arg("method") = "sift",
        py::arg("difficulties") = "easy,normal,hard", py::arg("repeats") = e.repeats, py::arg("seed") = e.seed,
        py::arg("pairs") = "", py::arg("max_side") = e.max_side, py::arg("max_keypoints") = d.model.max_keypoints,
        py::arg("rotations") = e.rotations, py::arg("refine") = e.refine, py::arg("model") = py::none(),
        py::arg("semantic") = py::none(), py::arg("device") = d.model.device,
        py::arg("precision") = d.model.precision,
        "The paper's benchmark of one method (or an ensemble 'a+b') on a dataset ('srif:DIR', 'nirvis:DIR', "
        "'mapdata:DIR', ...): a dict shaped as `mapglue eval --out` writes it");
  m.def("methods", &MethodNames, "The method names Matcher() knows");
  AddRegister(m);
}
