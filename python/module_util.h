// Helpers shared by the Python module's source files.
#pragma once

#include <pybind11/pybind11.h>

#include <nlohmann/json.hpp>
#include <string>

namespace mapglue::python {

// Python's json module turns the library's JSON into dicts and lists.
inline pybind11::object FromJson(const nlohmann::json& j) {
  return pybind11::module_::import("json").attr("loads")(j.dump());
}

inline bool IsPath(const pybind11::handle& o) {
  return pybind11::isinstance<pybind11::str>(o) || pybind11::hasattr(o, "__fspath__");
}

// A str or os.PathLike as a path string.
inline std::string PathOf(const pybind11::handle& o) {
  return pybind11::str(pybind11::module_::import("os").attr("fspath")(o));
}

// Registrar and the batch helpers (register_module.cc).
void AddRegister(pybind11::module_& m);

}  // namespace mapglue::python
