#pragma once
// A small RAII layer over the HDF5 C API for segforce's files (layout: docs/output-format.md).
//
// Files are written as NAME.part and renamed to NAME only by commit(), after the data reached the
// disk (fsync of the file, then of its folder): a result, snapshot or checkpoint is complete or
// absent. Every failure (unwritable folder, full disk) throws IoError naming the file and, where
// the system said why, the reason (errno text, e.g. "No space left on device").
#include <hdf5.h>

#include <cstdint>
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

  // Attributes on a group (created on demand, "/" for the root) or on an existing dataset. A number with a physical unit
  // gets a sibling string attribute NAME_unit; one without is dimensionless or a count.
  void attr(const std::string& group, const std::string& name, const std::string& value);
  void attr(const std::string& group, const std::string& name, double value, const std::string& unit = "");
  void attr_int(const std::string& group, const std::string& name, std::int64_t value);
  // A 1-D (cols = 1) or 2-D (rows x cols, row-major) dataset with a string attribute `unit`
  // ("1" when dimensionless).
  void dataset(const std::string& path, const std::vector<double>& data, std::size_t cols = 1,
               const std::string& unit = "");
  // A 1-D dataset of strings (fixed length: the longest plus its terminator; h5py reads bytes).
  void strings(const std::string& path, const std::vector<std::string>& data);
  void dataset(const std::string& path, const std::vector<std::int64_t>& data, std::size_t cols = 1,
               const std::string& unit = "");
  void dataset(const std::string& path, const std::vector<std::int32_t>& data, std::size_t cols = 1,
               const std::string& unit = "");
  void dataset(const std::string& path, const std::vector<std::uint8_t>& data, std::size_t cols = 1,
               const std::string& unit = "");
  // Time series: extendible 1-D datasets grown by one value per call.
  void append(const std::string& path, double value, const std::string& unit = "");
  void flush();
  // Closes, syncs and renames NAME.part -> NAME. Without it the destructor leaves only NAME.part
  // (an unfinished result stays visible as such).
  void commit();
  // Closes and removes NAME.part (a checkpoint that could not be completed).
  void abandon() noexcept;
  const std::string& path() const { return final_; }
  const std::string& part_path() const { return part_; }

 private:
  hid_t group(const std::string& path);
  void scalar_attr(const std::string& group, const std::string& name, hid_t file_type, hid_t mem_type,
                   const void* value);
  void write(const std::string& path, hid_t type, const void* data, std::size_t n, std::size_t cols,
             const std::string& unit);
  [[noreturn]] void fail(const std::string& what) const;
  hid_t file_ = -1;
  std::string final_, part_;
};

// Read access to a segforce HDF5 file (checkpoints, tests). Errors are IoError naming the file
// and the object.
class H5Input {
 public:
  explicit H5Input(const std::string& path);
  ~H5Input();
  H5Input(const H5Input&) = delete;
  H5Input& operator=(const H5Input&) = delete;

  bool exists(const std::string& path) const;
  bool is_group(const std::string& path) const;
  std::vector<std::string> members(const std::string& group) const;  // names of links in a group
  std::vector<std::string> attr_names(const std::string& object) const;
  bool attr_is_string(const std::string& object, const std::string& name) const;
  std::string attr_string(const std::string& object, const std::string& name) const;
  double attr_double(const std::string& object, const std::string& name) const;
  std::int64_t attr_int(const std::string& object, const std::string& name) const;
  // A dataset's values (converted by HDF5 to the asked type); `cols` receives the second
  // dimension (1 for a 1-D dataset).
  std::vector<double> doubles(const std::string& path, std::size_t* cols = nullptr) const;
  std::vector<std::int64_t> int64s(const std::string& path, std::size_t* cols = nullptr) const;
  std::vector<std::int32_t> int32s(const std::string& path, std::size_t* cols = nullptr) const;
  std::vector<std::uint8_t> bytes(const std::string& path, std::size_t* cols = nullptr) const;
  const std::string& path() const { return path_; }

 private:
  void read(const std::string& path, hid_t type, std::size_t elem, std::vector<char>& out, std::size_t* cols) const;
  [[noreturn]] void fail(const std::string& what) const;
  hid_t file_ = -1;
  std::string path_;
};

// Writes `text` to PATH atomically (PATH.part, fsync, rename, fsync of the folder).
void write_text_file(const std::string& path, const std::string& text);

// fsync of a finished file and the rename PATH.part -> PATH, then fsync of the folder so that the
// rename itself survives a power cut. Throws IoError naming both paths.
void sync_and_rename(const std::string& part, const std::string& final_path);

}  // namespace segforce
