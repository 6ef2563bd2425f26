#pragma once
// Reading back what H5Output wrote: numeric attributes and datasets, string attributes and
// string datasets. Read-only; every failure throws IoError naming the file and the object.
#include "host/io/h5.hpp"

#include <string>
#include <vector>

namespace segforce {

class H5TableReader {
 public:
  explicit H5TableReader(const std::string& path);
  ~H5TableReader();
  H5TableReader(const H5TableReader&) = delete;
  H5TableReader& operator=(const H5TableReader&) = delete;

  bool exists(const std::string& path) const;  // a group or dataset
  bool has_attr(const std::string& object, const std::string& name) const;
  std::string attr_string(const std::string& object, const std::string& name) const;
  double attr_number(const std::string& object, const std::string& name) const;
  // A 1-D or 2-D dataset of numbers, row-major; `cols` gets the number of columns (1 for 1-D).
  std::vector<double> numbers(const std::string& path, std::size_t* cols = nullptr) const;
  std::vector<std::string> strings(const std::string& path) const;
  const std::string& path() const { return path_; }

 private:
  [[noreturn]] void fail(const std::string& what) const;
  hid_t file_ = -1;
  std::string path_;
};

}  // namespace segforce
