#include "host/io/h5.hpp"

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>

#include <fcntl.h>
#include <unistd.h>

namespace segforce {

namespace {
// Silences HDF5's own error stack printing; segforce reports errors itself.
struct QuietHdf5 {
  QuietHdf5() { H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr); }
};
const QuietHdf5 quiet_hdf5;

std::string parent_of(const std::string& path) {
  auto p = path.rfind('/');
  return p == std::string::npos || p == 0 ? "/" : path.substr(0, p);
}

// The system's reason for the last failure, as ": text", or nothing when it gave none.
std::string reason(int err) { return err ? std::string(": ") + std::strerror(err) : std::string(); }

void string_attr(hid_t loc, const char* name, const std::string& value) {
  hid_t type = H5Tcopy(H5T_C_S1);
  H5Tset_size(type, value.size() + 1);
  H5Tset_strpad(type, H5T_STR_NULLTERM);
  hid_t space = H5Screate(H5S_SCALAR);
  if (H5Aexists(loc, name) > 0) H5Adelete(loc, name);
  hid_t a = H5Acreate2(loc, name, type, space, H5P_DEFAULT, H5P_DEFAULT);
  if (a >= 0) {
    H5Awrite(a, type, value.c_str());
    H5Aclose(a);
  }
  H5Sclose(space);
  H5Tclose(type);
}

void sync_path(const std::string& path, int flags) {
  const int fd = ::open(path.c_str(), flags);
  if (fd < 0) throw IoError("cannot open " + path + " to sync it" + reason(errno));
  const int rc = ::fsync(fd);
  const int err = errno;
  ::close(fd);
  // A folder on a file system that cannot sync folders (EINVAL) is no reason to stop.
  if (rc != 0 && !(flags & O_DIRECTORY && err == EINVAL)) throw IoError("cannot sync " + path + reason(err));
}
}  // namespace

void sync_and_rename(const std::string& part, const std::string& final_path) {
  errno = 0;
  sync_path(part, O_RDONLY);
  if (std::rename(part.c_str(), final_path.c_str()) != 0)
    throw IoError("cannot rename " + part + " to " + final_path + reason(errno));
  const std::string dir = std::filesystem::path(final_path).parent_path().string();
  sync_path(dir.empty() ? "." : dir, O_RDONLY | O_DIRECTORY);
}

void write_text_file(const std::string& path, const std::string& text) {
  const std::string part = path + ".part";
  errno = 0;
  {
    std::ofstream out(part, std::ios::binary | std::ios::trunc);
    if (!out) throw IoError("cannot create " + part + reason(errno));
    out << text;
    out.flush();
    if (!out) {
      const int err = errno;
      out.close();
      std::remove(part.c_str());
      throw IoError("writing " + part + " failed" + reason(err));
    }
  }
  sync_and_rename(part, path);
}

H5Output::H5Output(const std::string& final_path) : final_(final_path), part_(final_path + ".part") {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path dir = fs::path(final_).parent_path();
  if (!dir.empty()) fs::create_directories(dir, ec);
  if (ec) throw IoError("cannot create output folder " + dir.string() + ": " + ec.message());
  errno = 0;
  file_ = H5Fcreate(part_.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  if (file_ < 0) {
    const int err = errno;
    throw IoError("cannot create output file " + part_ + reason(err) + " (is the folder writable?)");
  }
}

H5Output::~H5Output() {
  if (file_ >= 0) H5Fclose(file_);
}

void H5Output::fail(const std::string& what) const {
  const int err = errno;
  throw IoError("writing " + part_ + ": " + what + " failed" + (err ? reason(err) : " (disk full or not writable?)"));
}

hid_t H5Output::group(const std::string& path) {
  // An existing object may be a group or a dataset (attributes go on both).
  if (path == "/" || path.empty()) return H5Oopen(file_, "/", H5P_DEFAULT);
  if (H5Lexists(file_, path.c_str(), H5P_DEFAULT) > 0) return H5Oopen(file_, path.c_str(), H5P_DEFAULT);
  const std::string parent = parent_of(path);
  if (parent != "/") H5Oclose(group(parent));
  hid_t g = H5Gcreate2(file_, path.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  if (g < 0) fail("creating group " + path);
  return g;
}

void H5Output::attr(const std::string& grp, const std::string& name, const std::string& value) {
  errno = 0;
  hid_t g = group(grp);
  hid_t type = H5Tcopy(H5T_C_S1);
  H5Tset_size(type, value.size() + 1);
  H5Tset_strpad(type, H5T_STR_NULLTERM);
  hid_t space = H5Screate(H5S_SCALAR);
  if (H5Aexists(g, name.c_str()) > 0) H5Adelete(g, name.c_str());
  hid_t a = H5Acreate2(g, name.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT);
  const herr_t st = a < 0 ? -1 : H5Awrite(a, type, value.c_str());
  if (a >= 0) H5Aclose(a);
  H5Sclose(space);
  H5Tclose(type);
  H5Oclose(g);
  if (st < 0) fail("attribute " + grp + "@" + name);
}

void H5Output::scalar_attr(const std::string& grp, const std::string& name, hid_t file_type, hid_t mem_type,
                           const void* value) {
  errno = 0;
  hid_t g = group(grp);
  hid_t space = H5Screate(H5S_SCALAR);
  if (H5Aexists(g, name.c_str()) > 0) H5Adelete(g, name.c_str());
  hid_t a = H5Acreate2(g, name.c_str(), file_type, space, H5P_DEFAULT, H5P_DEFAULT);
  const herr_t st = a < 0 ? -1 : H5Awrite(a, mem_type, value);
  if (a >= 0) H5Aclose(a);
  H5Sclose(space);
  H5Oclose(g);
  if (st < 0) fail("attribute " + grp + "@" + name);
}

void H5Output::attr(const std::string& grp, const std::string& name, double value, const std::string& unit) {
  scalar_attr(grp, name, H5T_NATIVE_DOUBLE, H5T_NATIVE_DOUBLE, &value);
  if (!unit.empty()) attr(grp, name + "_unit", unit);
}

void H5Output::attr_int(const std::string& grp, const std::string& name, std::int64_t value) {
  scalar_attr(grp, name, H5T_STD_I64LE, H5T_NATIVE_INT64, &value);
}

void H5Output::write(const std::string& path, hid_t type, const void* data, std::size_t n, std::size_t cols,
                     const std::string& unit) {
  errno = 0;
  const std::string parent = parent_of(path);
  if (parent != "/") H5Oclose(group(parent));
  hsize_t dims[2] = {cols ? n / cols : 0, cols};
  hid_t space = H5Screate_simple(cols > 1 ? 2 : 1, dims, nullptr);
  hid_t d = H5Dcreate2(file_, path.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  herr_t st = d < 0 ? -1 : 0;
  if (st >= 0 && n > 0) st = H5Dwrite(d, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, data);
  if (st >= 0) string_attr(d, "unit", unit.empty() ? "1" : unit);
  if (d >= 0) H5Dclose(d);
  H5Sclose(space);
  if (st < 0) fail("dataset " + path);
}

void H5Output::dataset(const std::string& path, const std::vector<double>& data, std::size_t cols,
                       const std::string& unit) {
  write(path, H5T_NATIVE_DOUBLE, data.data(), data.size(), cols, unit);
}
void H5Output::dataset(const std::string& path, const std::vector<std::int64_t>& data, std::size_t cols,
                       const std::string& unit) {
  write(path, H5T_NATIVE_INT64, data.data(), data.size(), cols, unit);
}
void H5Output::dataset(const std::string& path, const std::vector<std::int32_t>& data, std::size_t cols,
                       const std::string& unit) {
  write(path, H5T_NATIVE_INT32, data.data(), data.size(), cols, unit);
}
void H5Output::dataset(const std::string& path, const std::vector<std::uint8_t>& data, std::size_t cols,
                       const std::string& unit) {
  write(path, H5T_NATIVE_UINT8, data.data(), data.size(), cols, unit);
}

void H5Output::strings(const std::string& path, const std::vector<std::string>& data) {
  const std::string parent = parent_of(path);
  if (parent != "/") H5Gclose(group(parent));
  std::size_t width = 1;
  for (const auto& s : data) width = std::max(width, s.size() + 1);
  std::vector<char> buf(width * data.size(), '\0');
  for (std::size_t i = 0; i < data.size(); ++i) std::copy(data[i].begin(), data[i].end(), buf.begin() + i * width);
  hid_t type = H5Tcopy(H5T_C_S1);
  H5Tset_size(type, width);
  H5Tset_strpad(type, H5T_STR_NULLTERM);
  hsize_t dims[1] = {data.size()};
  hid_t space = H5Screate_simple(1, dims, nullptr);
  hid_t d = H5Dcreate2(file_, path.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  const herr_t st = d < 0 ? -1 : (data.empty() ? 0 : H5Dwrite(d, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data()));
  if (d >= 0) H5Dclose(d);
  H5Sclose(space);
  H5Tclose(type);
  if (st < 0) fail("dataset " + path);
}

void H5Output::append(const std::string& path, double value, const std::string& unit) {
  errno = 0;
  hid_t d;
  if (H5Lexists(file_, path.c_str(), H5P_DEFAULT) > 0) {
    d = H5Dopen2(file_, path.c_str(), H5P_DEFAULT);
  } else {
    const std::string parent = parent_of(path);
    if (parent != "/") H5Oclose(group(parent));
    hsize_t dims[1] = {0}, maxdims[1] = {H5S_UNLIMITED}, chunk[1] = {1024};
    hid_t space = H5Screate_simple(1, dims, maxdims);
    hid_t plist = H5Pcreate(H5P_DATASET_CREATE);
    H5Pset_chunk(plist, 1, chunk);
    d = H5Dcreate2(file_, path.c_str(), H5T_NATIVE_DOUBLE, space, H5P_DEFAULT, plist, H5P_DEFAULT);
    H5Pclose(plist);
    H5Sclose(space);
    if (d < 0) fail("dataset " + path);
    string_attr(d, "unit", unit.empty() ? "1" : unit);
  }
  hid_t space = H5Dget_space(d);
  hsize_t n[1];
  H5Sget_simple_extent_dims(space, n, nullptr);
  H5Sclose(space);
  hsize_t grown[1] = {n[0] + 1};
  herr_t st = H5Dset_extent(d, grown);
  space = H5Dget_space(d);
  hsize_t start[1] = {n[0]}, count[1] = {1};
  H5Sselect_hyperslab(space, H5S_SELECT_SET, start, nullptr, count, nullptr);
  hid_t mem = H5Screate_simple(1, count, nullptr);
  if (st >= 0) st = H5Dwrite(d, H5T_NATIVE_DOUBLE, mem, space, H5P_DEFAULT, &value);
  H5Sclose(mem);
  H5Sclose(space);
  H5Dclose(d);
  if (st < 0) fail("appending to " + path);
}

void H5Output::flush() {
  errno = 0;
  if (H5Fflush(file_, H5F_SCOPE_GLOBAL) < 0) fail("flush");
}

void H5Output::commit() {
  errno = 0;
  const herr_t st = H5Fclose(file_);
  file_ = -1;
  if (st < 0) fail("closing the file");
  sync_and_rename(part_, final_);
}

void H5Output::abandon() noexcept {
  if (file_ >= 0) H5Fclose(file_);
  file_ = -1;
  std::remove(part_.c_str());
}

// ---------------------------------------------------------------------------------------------

H5Input::H5Input(const std::string& path) : path_(path) {
  errno = 0;
  file_ = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (file_ < 0) {
    const int err = errno;
    throw IoError("cannot open " + path + " as an HDF5 file" + reason(err));
  }
}

H5Input::~H5Input() {
  if (file_ >= 0) H5Fclose(file_);
}

void H5Input::fail(const std::string& what) const { throw IoError(path_ + ": " + what); }

bool H5Input::exists(const std::string& path) const {
  if (path == "/") return true;
  // Every prefix must exist for H5Lexists to answer without an error.
  std::size_t pos = 0;
  while ((pos = path.find('/', pos + 1)) != std::string::npos)
    if (H5Lexists(file_, path.substr(0, pos).c_str(), H5P_DEFAULT) <= 0) return false;
  return H5Lexists(file_, path.c_str(), H5P_DEFAULT) > 0;
}

namespace {
herr_t collect_link(hid_t, const char* name, const H5L_info_t*, void* data) {
  static_cast<std::vector<std::string>*>(data)->push_back(name);
  return 0;
}
herr_t collect_attr(hid_t, const char* name, const H5A_info_t*, void* data) {
  static_cast<std::vector<std::string>*>(data)->push_back(name);
  return 0;
}
}  // namespace

bool H5Input::is_group(const std::string& path) const {
  if (!exists(path)) return false;
  H5O_info_t info;
  return H5Oget_info_by_name(file_, path.c_str(), &info, H5P_DEFAULT) >= 0 && info.type == H5O_TYPE_GROUP;
}

std::vector<std::string> H5Input::members(const std::string& group) const {
  std::vector<std::string> out;
  if (!exists(group)) return out;
  hid_t g = H5Gopen2(file_, group.c_str(), H5P_DEFAULT);
  if (g < 0) fail(group + " is not a group");
  hsize_t idx = 0;
  H5Literate(g, H5_INDEX_NAME, H5_ITER_INC, &idx, collect_link, &out);
  H5Oclose(g);
  return out;
}

std::vector<std::string> H5Input::attr_names(const std::string& object) const {
  std::vector<std::string> out;
  if (!exists(object)) return out;
  hid_t o = H5Oopen(file_, object.c_str(), H5P_DEFAULT);
  if (o < 0) fail("cannot open " + object);
  hsize_t idx = 0;
  H5Aiterate2(o, H5_INDEX_NAME, H5_ITER_INC, &idx, collect_attr, &out);
  H5Oclose(o);
  return out;
}

bool H5Input::attr_is_string(const std::string& object, const std::string& name) const {
  if (!exists(object)) fail("no " + object);
  hid_t a = H5Aopen_by_name(file_, object.c_str(), name.c_str(), H5P_DEFAULT, H5P_DEFAULT);
  if (a < 0) fail("no attribute " + object + "@" + name);
  hid_t type = H5Aget_type(a);
  const bool is = H5Tget_class(type) == H5T_STRING;
  H5Tclose(type);
  H5Aclose(a);
  return is;
}

std::string H5Input::attr_string(const std::string& object, const std::string& name) const {
  if (!exists(object)) fail("no " + object);
  hid_t a = H5Aopen_by_name(file_, object.c_str(), name.c_str(), H5P_DEFAULT, H5P_DEFAULT);
  if (a < 0) fail("no attribute " + object + "@" + name);
  hid_t type = H5Aget_type(a);
  std::string out;
  bool ok = H5Tget_class(type) == H5T_STRING;
  if (ok && H5Tis_variable_str(type) > 0) {  // as h5py writes them
    hid_t mem = H5Tcopy(H5T_C_S1);
    H5Tset_size(mem, H5T_VARIABLE);
    H5Tset_cset(mem, H5Tget_cset(type));  // HDF5 converts neither ASCII <-> UTF-8
    char* text = nullptr;
    ok = H5Aread(a, mem, &text) >= 0;
    if (ok && text) out = text;
    if (text) H5free_memory(text);
    H5Tclose(mem);
  } else if (ok) {
    const std::size_t n = H5Tget_size(type);
    std::vector<char> buf(n + 1, '\0');
    hid_t mem = H5Tcopy(H5T_C_S1);
    H5Tset_size(mem, n);
    H5Tset_cset(mem, H5Tget_cset(type));
    ok = H5Aread(a, mem, buf.data()) >= 0;
    H5Tclose(mem);
    out = buf.data();
  }
  H5Tclose(type);
  H5Aclose(a);
  if (!ok) fail("attribute " + object + "@" + name + " is not a string");
  return out;
}

double H5Input::attr_double(const std::string& object, const std::string& name) const {
  if (!exists(object)) fail("no " + object);
  hid_t a = H5Aopen_by_name(file_, object.c_str(), name.c_str(), H5P_DEFAULT, H5P_DEFAULT);
  if (a < 0) fail("no attribute " + object + "@" + name);
  double v = 0;
  const herr_t st = H5Aread(a, H5T_NATIVE_DOUBLE, &v);
  H5Aclose(a);
  if (st < 0) fail("attribute " + object + "@" + name + " is not a number");
  return v;
}

std::int64_t H5Input::attr_int(const std::string& object, const std::string& name) const {
  if (!exists(object)) fail("no " + object);
  hid_t a = H5Aopen_by_name(file_, object.c_str(), name.c_str(), H5P_DEFAULT, H5P_DEFAULT);
  if (a < 0) fail("no attribute " + object + "@" + name);
  std::int64_t v = 0;
  const herr_t st = H5Aread(a, H5T_NATIVE_INT64, &v);
  H5Aclose(a);
  if (st < 0) fail("attribute " + object + "@" + name + " is not an integer");
  return v;
}

void H5Input::read(const std::string& path, hid_t type, std::size_t elem, std::vector<char>& out,
                   std::size_t* cols) const {
  if (!exists(path)) fail("no dataset " + path);
  hid_t d = H5Dopen2(file_, path.c_str(), H5P_DEFAULT);
  if (d < 0) fail(path + " is not a dataset");
  hid_t s = H5Dget_space(d);
  const int rank = H5Sget_simple_extent_ndims(s);
  hsize_t dims[2] = {0, 1};
  bool ok = rank == 1 || rank == 2;
  if (ok) H5Sget_simple_extent_dims(s, dims, nullptr);
  H5Sclose(s);
  const std::size_t n = ok ? static_cast<std::size_t>(dims[0] * (rank == 2 ? dims[1] : 1)) : 0;
  out.assign(n * elem, 0);
  if (ok && n > 0) ok = H5Dread(d, type, H5S_ALL, H5S_ALL, H5P_DEFAULT, out.data()) >= 0;
  H5Dclose(d);
  if (!ok) fail("cannot read dataset " + path + " (damaged file, or not a 1-D or 2-D array of numbers)");
  if (cols) *cols = rank == 2 ? static_cast<std::size_t>(dims[1]) : 1;
}

namespace {
template <class T>
std::vector<T> from_bytes(const std::vector<char>& raw) {
  std::vector<T> v(raw.size() / sizeof(T));
  if (!v.empty()) std::memcpy(v.data(), raw.data(), raw.size());
  return v;
}
}  // namespace

std::vector<double> H5Input::doubles(const std::string& path, std::size_t* cols) const {
  std::vector<char> raw;
  read(path, H5T_NATIVE_DOUBLE, sizeof(double), raw, cols);
  return from_bytes<double>(raw);
}
std::vector<std::int64_t> H5Input::int64s(const std::string& path, std::size_t* cols) const {
  std::vector<char> raw;
  read(path, H5T_NATIVE_INT64, sizeof(std::int64_t), raw, cols);
  return from_bytes<std::int64_t>(raw);
}
std::vector<std::int32_t> H5Input::int32s(const std::string& path, std::size_t* cols) const {
  std::vector<char> raw;
  read(path, H5T_NATIVE_INT32, sizeof(std::int32_t), raw, cols);
  return from_bytes<std::int32_t>(raw);
}
std::vector<std::uint8_t> H5Input::bytes(const std::string& path, std::size_t* cols) const {
  std::vector<char> raw;
  read(path, H5T_NATIVE_UINT8, 1, raw, cols);
  return from_bytes<std::uint8_t>(raw);
}

}  // namespace segforce
