#pragma once
// A small RAII layer over the HDF5 C API for segforce's output files.
//
// Files are written as NAME.part and renamed to NAME only by commit(): a result is complete or
// absent. Every failure (unwritable folder, full disk) throws IoError naming the file.
#include <hdf5.h>

#include <stdexcept>
#include <string>
#include <vector>

namespace segforce {

struct IoError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

class H5Output {
 public:
  explicit H5Output(const std::string& final_path);
  ~H5Output();
  H5Output(const H5Output&) = delete;
  H5Output& operator=(const H5Output&) = delete;

  // Attributes on a group (created on demand, "/" for the root).
  void attr(const std::string& group, const std::string& name, const std::string& value);
  void attr(const std::string& group, const std::string& name, double value, const std::string& unit = "");
  // A 1-D or 2-D dataset of doubles (rows x cols, row-major); `unit` stored as attribute.
  void dataset(const std::string& path, const std::vector<double>& data, std::size_t cols = 1,
               const std::string& unit = "");
  // A 1-D dataset of strings (fixed length: the longest plus its terminator; h5py reads bytes).
  void strings(const std::string& path, const std::vector<std::string>& data);
  // Time series: extendible 1-D datasets grown by one value per call.
  void append(const std::string& path, double value, const std::string& unit = "");
  void flush();
  // Closes and renames NAME.part -> NAME. Without it the destructor leaves only NAME.part.
  void commit();
  const std::string& path() const { return final_; }

 private:
  hid_t group(const std::string& path);
  [[noreturn]] void fail(const std::string& what) const;
  hid_t file_ = -1;
  std::string final_, part_;
};

}  // namespace segforce
