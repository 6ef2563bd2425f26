#pragma once
// Time series of a run, kept in memory (they belong to its checkpoint) and written to the result
// file when the run finishes: one 1-D dataset per series, with its unit.
#include "host/io/h5.hpp"

#include <algorithm>
#include <limits>
#include <string>
#include <utility>
#include <vector>

namespace segforce {

class SeriesSet {
 public:
  // The series a driver records, as (dataset path, unit); the first is the samples' time. Those
  // named in added_later came in a later version than some checkpoints: fields() reads such a
  // checkpoint with NaN for that series' earlier samples instead of refusing it.
  explicit SeriesSet(std::vector<std::pair<std::string, std::string>> paths_units,
                     const std::vector<std::string>& added_later = {}) {
    for (auto& [path, unit] : paths_units) {
      const bool later = std::find(added_later.begin(), added_later.end(), path) != added_later.end();
      series_.push_back({std::move(path), std::move(unit), {}, later});
    }
  }
  // Appends one value to the series with that path (std::out_of_range for a path not declared).
  void append(const std::string& path, double value) {
    for (auto& s : series_)
      if (s.path == path) return s.values.push_back(value);
    throw std::out_of_range("SeriesSet: no series " + path);
  }
  // The values of the series with that path (std::out_of_range for a path not declared).
  const std::vector<double>& values(const std::string& path) const {
    for (const auto& s : series_)
      if (s.path == path) return s.values;
    throw std::out_of_range("SeriesSet: no series " + path);
  }
  void write(H5Output& out) const {
    for (const auto& s : series_) out.dataset(s.path, s.values, 1, s.unit);
  }
  template <class A>
  void fields(A& a) {
    for (auto& s : series_) {
      if (s.added_later && !a.has("series" + s.path)) {
        s.values.assign(series_.front().values.size(), std::numeric_limits<double>::quiet_NaN());
        continue;
      }
      a("series" + s.path, s.values);
    }
  }

 private:
  struct Series {
    std::string path, unit;
    std::vector<double> values;
    bool added_later = false;
  };
  std::vector<Series> series_;
};

}  // namespace segforce
