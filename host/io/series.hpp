#pragma once
// Time series of a run, kept in memory (they belong to its checkpoint) and written to the result
// file when the run finishes: one 1-D dataset per series, with its unit.
#include "host/io/h5.hpp"

#include <string>
#include <utility>
#include <vector>

namespace segforce {

class SeriesSet {
 public:
  // The series a driver records, as (dataset path, unit).
  explicit SeriesSet(std::vector<std::pair<std::string, std::string>> paths_units) {
    for (auto& [path, unit] : paths_units) series_.push_back({std::move(path), std::move(unit), {}});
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
    for (auto& s : series_) a("series" + s.path, s.values);
  }

 private:
  struct Series {
    std::string path, unit;
    std::vector<double> values;
  };
  std::vector<Series> series_;
};

}  // namespace segforce
