// The one JSON mechanism of every configuration struct (MatcherConfig, KeypointConfig, ModelConfig,
// DataOptions, TrainConfig and the option structs nested in them).
//
// Each struct lists its fields once, in a static member template beside them:
//
//   template <class Self, class Visit>
//   static void Fields(Self& self, Visit&& visit) {   // Self: the struct, const or not
//     visit("n_layers", self.n_layers);
//     visit("teacher_kind", self.teacher.kind);       // a nested struct's field under a flat key
//     visit("matcher", self.matcher);                  // a struct with Fields of its own: a JSON object
//   }
//
// and ConfigToJson / ConfigFromJson below walk that list. Why this one of the three styles the
// project had (an X-macro, a field visitor, if/else chains): the list is plain C++ (no macro), it
// serves both directions, so reading and writing cannot drift apart, and the key is written beside
// the field, so a nested C++ struct keeps the flat JSON keys that existing files use. If/else chains
// repeat every key twice; an X-macro can name neither a key that differs from the field nor a
// field of a nested struct.
//
// Reading is over the values already in the struct (the defaults): keys absent from the JSON keep
// them. An unknown key, or a value of the wrong type, is an Error naming the key with its path
// (`data.sources[].spec`); the callers that read a file add its name.
#pragma once

#include <cmath>
#include <cstdint>
#include <limits>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "mapglue/core/error.h"

namespace mapglue {

namespace config_json {

// Whether T lists its fields (has the static Fields template above).
struct NoVisit {
  template <class V>
  void operator()(const char*, V&) const {}
};
template <class T, class = void>
struct HasFields : std::false_type {};
template <class T>
struct HasFields<T, std::void_t<decltype(T::Fields(std::declval<T&>(), std::declval<NoVisit&>()))>> : std::true_type {};

template <class T>
struct IsVector : std::false_type {};
template <class T>
struct IsVector<std::vector<T>> : std::true_type {};

template <class T>
const char* Expected() {
  if constexpr (HasFields<T>::value) {
    return "an object";
  } else if constexpr (IsVector<T>::value) {
    return "an array";
  } else if constexpr (std::is_same_v<T, bool>) {
    return "true or false";
  } else if constexpr (std::is_arithmetic_v<T>) {
    return "a number";
  } else if constexpr (std::is_same_v<T, std::string>) {
    return "a string";
  } else {
    return "a value of another type";
  }
}

// An integer field takes a whole number in its type's range: 2.5 is not read as 2, nor -1 as a
// huge unsigned value (2.0 is accepted: some JSON writers give every number a fraction).
template <class T>
void ReadInteger(const nlohmann::json& j, const std::string& path, const std::string& what, T* value) {
  using Limits = std::numeric_limits<T>;
  bool whole = j.is_number_integer(), fits = false;
  if (j.is_number_unsigned()) {
    fits = j.get<uint64_t>() <= static_cast<uint64_t>(Limits::max());
  } else if (j.is_number_integer()) {
    const int64_t i = j.get<int64_t>();
    fits = i < 0 ? Limits::is_signed && i >= static_cast<int64_t>(Limits::min())
                 : static_cast<uint64_t>(i) <= static_cast<uint64_t>(Limits::max());
  } else if (j.is_number_float()) {
    const double d = j.get<double>();
    whole = std::isfinite(d) && d == std::floor(d);
    fits = d >= static_cast<double>(Limits::min()) && d < static_cast<double>(Limits::max()) + 1.0;
  }
  Require(whole, what, ": '", path, "' must be an integer, not ", j.is_number() ? j.dump() : j.type_name());
  Require(fits, what, ": '", path, "' = ", j.dump(), " is out of range");
  if (j.is_number_unsigned()) {
    *value = static_cast<T>(j.get<uint64_t>());
  } else if (j.is_number_integer()) {
    *value = static_cast<T>(j.get<int64_t>());
  } else {
    *value = static_cast<T>(j.get<double>());
  }
}

template <class T>
nlohmann::json Write(const T& value);

template <class T>
void Read(const nlohmann::json& j, const std::string& path, const std::string& what, T* value);

template <class T>
nlohmann::json WriteFields(const T& config) {
  nlohmann::json j = nlohmann::json::object();
  T::Fields(config, [&](const char* key, const auto& field) { j[key] = Write(field); });
  return j;
}

// `prefix`: the path of the object ("" at the top, "data." inside the key data).
template <class T>
void ReadFields(const nlohmann::json& j, const std::string& prefix, const std::string& what, T* config) {
  std::set<std::string> known;
  T::Fields(*config, [&](const char* key, auto& field) {
    known.insert(key);
    const auto it = j.find(key);
    if (it != j.end()) Read(*it, prefix + key, what, &field);
  });
  for (const auto& item : j.items())
    Require(known.count(item.key()) > 0, what, ": unknown key '", prefix, item.key(), "'");
}

template <class T>
nlohmann::json Write(const T& value) {
  if constexpr (HasFields<T>::value) {
    return WriteFields(value);
  } else if constexpr (IsVector<T>::value) {
    nlohmann::json a = nlohmann::json::array();
    for (const auto& element : value) a.push_back(Write(element));
    return a;
  } else {
    return nlohmann::json(value);
  }
}

template <class T>
void Read(const nlohmann::json& j, const std::string& path, const std::string& what, T* value) {
  if constexpr (HasFields<T>::value) {
    Require(j.is_object(), what, ": '", path, "' must be ", Expected<T>(), ", not ", j.type_name());
    ReadFields(j, path + ".", what, value);
  } else if constexpr (IsVector<T>::value) {
    Require(j.is_array(), what, ": '", path, "' must be ", Expected<T>(), ", not ", j.type_name());
    T elements;
    for (const auto& e : j) {
      typename T::value_type element{};  // an element is read over the element type's defaults
      Read(e, path + "[]", what, &element);
      elements.push_back(std::move(element));
    }
    *value = std::move(elements);
  } else if constexpr (std::is_integral_v<T> && !std::is_same_v<T, bool>) {
    ReadInteger(j, path, what, value);
  } else {
    try {
      j.get_to(*value);  // nlohmann's conversions (a number for a bool field is an error, a bool for a number is not)
    } catch (const nlohmann::json::exception&) {
      Fail(what, ": '", path, "' must be ", Expected<T>(), ", not ", j.type_name());
    }
  }
}

}  // namespace config_json

// The JSON object of `config`: every key its Fields lists.
template <class T>
nlohmann::json ConfigToJson(const T& config) {
  return config_json::WriteFields(config);
}

// Reads the keys present in `j` over `config`. `what` starts every error ("train config").
template <class T>
void ConfigFromJson(const nlohmann::json& j, const std::string& what, T* config) {
  Require(j.is_object(), what, ": expected a JSON object, not ", j.type_name());
  config_json::ReadFields(j, "", what, config);
}

// A T read over `base` (T's defaults), then checked (T::Check).
template <class T>
T CheckedConfigFromJson(const nlohmann::json& j, const std::string& what, T base = T()) {
  ConfigFromJson(j, what, &base);
  base.Check();
  return base;
}

}  // namespace mapglue
