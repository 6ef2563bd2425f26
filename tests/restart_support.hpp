#pragma once
// Bitwise comparison of saved engine states, shared by the restart tests.
#include "kernels/engine.hpp"

#include <gtest/gtest.h>

#include <cstring>
#include <functional>
#include <string>
#include <vector>

namespace segforce::test {

// Index of the first element whose bits differ, or -1 when the arrays are identical.
template <class T>
long first_difference(const std::vector<T>& a, const std::vector<T>& b) {
  if (a.size() != b.size()) return 0;
  for (std::size_t i = 0; i < a.size(); ++i)
    if (std::memcmp(&a[i], &b[i], sizeof(T)) != 0) return static_cast<long>(i);
  return -1;
}

// Every array of two saved states, bit for bit; failures name the array and the first entry.
inline ::testing::AssertionResult same_bits(const EngineState& a, const EngineState& b) {
  std::string diff;
  auto check = [&](const char* name, const auto& x, const auto& y) {
    const long k = first_difference(x, y);
    if (k >= 0)
      diff += std::string(" ") + name + " (sizes " + std::to_string(x.size()) + ", " + std::to_string(y.size()) +
              ", first difference at " + std::to_string(k) + ")";
  };
  if (a.step != b.step) diff += " step " + std::to_string(a.step) + " vs " + std::to_string(b.step);
  if (a.rebuilds != b.rebuilds) diff += " rebuilds " + std::to_string(a.rebuilds) + " vs " + std::to_string(b.rebuilds);
  check("x", a.x, b.x);
  check("v", a.v, b.v);
  check("w", a.w, b.w);
  check("f", a.f, b.f);
  check("t", a.t, b.t);
  check("x_build", a.x_build, b.x_build);
  check("radius", a.radius, b.radius);
  check("mass", a.mass, b.mass);
  check("inertia", a.inertia, b.inertia);
  check("material", a.material, b.material);
  check("mobility", a.mobility, b.mobility);
  check("flags", a.flags, b.flags);
  check("system", a.system, b.system);
  check("spring_pairs", a.spring_pairs, b.spring_pairs);
  check("springs", a.springs, b.springs);
  check("okey", a.okey, b.okey);
  check("controls", a.controls, b.controls);
  check("frame_shift", a.frame_shift, b.frame_shift);
  if (diff.empty()) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << "states differ:" << diff;
}

}  // namespace segforce::test

#include "host/io/h5.hpp"

namespace segforce::test {

// Every dataset under `group` (recursively) and every attribute of the groups in `attr_groups`
// of two result files, bit for bit. Root attributes (wall time, host, ...) are not compared.
inline ::testing::AssertionResult same_results(const std::string& a, const std::string& b,
                                               const std::vector<std::string>& groups,
                                               const std::vector<std::string>& attr_groups) {
  H5Input fa(a), fb(b);
  std::string diff;
  long compared = 0;
  std::function<void(const std::string&)> walk = [&](const std::string& g) {
    const auto ma = fa.members(g), mb = fb.members(g);
    if (ma != mb) diff += " members of " + g + " differ;";
    for (const auto& m : ma) {
      const std::string path = (g == "/" ? "" : g) + "/" + m;
      if (fa.is_group(path)) {
        walk(path);
        continue;
      }
      if (!fb.exists(path)) continue;
      ++compared;
      const long k = first_difference(fa.doubles(path), fb.doubles(path));
      if (k >= 0) diff += " " + path + " (first difference at " + std::to_string(k) + ");";
    }
  };
  for (const auto& g : groups)
    if (fa.exists(g) || fb.exists(g)) walk(g);
  for (const auto& g : attr_groups) {
    const auto na = fa.attr_names(g), nb = fb.attr_names(g);
    if (na != nb) diff += " attributes of " + g + " differ;";
    for (const auto& n : na) {
      if (!fb.exists(g)) break;
      ++compared;
      if (fa.attr_is_string(g, n)) {
        if (fa.attr_string(g, n) != fb.attr_string(g, n)) diff += " " + g + "@" + n + ";";
      } else {
        const double x = fa.attr_double(g, n), y = fb.attr_double(g, n);
        if (std::memcmp(&x, &y, sizeof x) != 0) diff += " " + g + "@" + n + ";";
      }
    }
  }
  if (compared == 0) return ::testing::AssertionFailure() << "nothing compared";
  if (diff.empty()) return ::testing::AssertionSuccess() << compared << " objects identical";
  return ::testing::AssertionFailure() << "results differ:" << diff;
}

}  // namespace segforce::test
