#include "host/io/h5.hpp"

#include <algorithm>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>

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
}  // namespace

H5Output::H5Output(const std::string& final_path) : final_(final_path), part_(final_path + ".part") {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path dir = fs::path(final_).parent_path();
  if (!dir.empty()) fs::create_directories(dir, ec);
  if (ec) throw IoError("cannot create output folder " + dir.string() + ": " + ec.message());
  file_ = H5Fcreate(part_.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  if (file_ < 0) {
    const int err = errno;
    throw IoError("cannot create output file " + part_ + (err ? std::string(": ") + std::strerror(err) : "") +
                  " (is the folder writable?)");
  }
}

H5Output::~H5Output() {
  if (file_ >= 0) H5Fclose(file_);
}

void H5Output::fail(const std::string& what) const {
  throw IoError("writing " + part_ + ": " + what + " failed (disk full or not writable?)");
}

hid_t H5Output::group(const std::string& path) {
  if (path == "/" || path.empty()) return H5Gopen2(file_, "/", H5P_DEFAULT);
  if (H5Lexists(file_, path.c_str(), H5P_DEFAULT) > 0) return H5Gopen2(file_, path.c_str(), H5P_DEFAULT);
  const std::string parent = parent_of(path);
  if (parent != "/") H5Gclose(group(parent));
  hid_t g = H5Gcreate2(file_, path.c_str(), H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  if (g < 0) fail("creating group " + path);
  return g;
}

void H5Output::attr(const std::string& grp, const std::string& name, const std::string& value) {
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
  H5Gclose(g);
  if (st < 0) fail("attribute " + grp + "@" + name);
}

void H5Output::attr(const std::string& grp, const std::string& name, double value, const std::string& unit) {
  hid_t g = group(grp);
  hid_t space = H5Screate(H5S_SCALAR);
  if (H5Aexists(g, name.c_str()) > 0) H5Adelete(g, name.c_str());
  hid_t a = H5Acreate2(g, name.c_str(), H5T_NATIVE_DOUBLE, space, H5P_DEFAULT, H5P_DEFAULT);
  const herr_t st = a < 0 ? -1 : H5Awrite(a, H5T_NATIVE_DOUBLE, &value);
  if (a >= 0) H5Aclose(a);
  H5Sclose(space);
  H5Gclose(g);
  if (st < 0) fail("attribute " + grp + "@" + name);
  if (!unit.empty()) attr(grp, name + "_unit", unit);
}

void H5Output::dataset(const std::string& path, const std::vector<double>& data, std::size_t cols,
                       const std::string& unit) {
  const std::string parent = parent_of(path);
  if (parent != "/") H5Gclose(group(parent));
  hsize_t dims[2] = {cols ? data.size() / cols : 0, cols};
  hid_t space = H5Screate_simple(cols > 1 ? 2 : 1, dims, nullptr);
  hid_t d = H5Dcreate2(file_, path.c_str(), H5T_NATIVE_DOUBLE, space, H5P_DEFAULT, H5P_DEFAULT, H5P_DEFAULT);
  const herr_t st = d < 0 ? -1 : H5Dwrite(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, data.data());
  if (d >= 0) H5Dclose(d);
  H5Sclose(space);
  if (st < 0) fail("dataset " + path);
  if (!unit.empty()) {
    hid_t dd = H5Dopen2(file_, path.c_str(), H5P_DEFAULT);
    hid_t type = H5Tcopy(H5T_C_S1);
    H5Tset_size(type, unit.size() + 1);
    hid_t sp = H5Screate(H5S_SCALAR);
    hid_t a = H5Acreate2(dd, "unit", type, sp, H5P_DEFAULT, H5P_DEFAULT);
    H5Awrite(a, type, unit.c_str());
    H5Aclose(a);
    H5Sclose(sp);
    H5Tclose(type);
    H5Dclose(dd);
  }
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
  hid_t d;
  if (H5Lexists(file_, path.c_str(), H5P_DEFAULT) > 0) {
    d = H5Dopen2(file_, path.c_str(), H5P_DEFAULT);
  } else {
    const std::string parent = parent_of(path);
    if (parent != "/") H5Gclose(group(parent));
    hsize_t dims[1] = {0}, maxdims[1] = {H5S_UNLIMITED}, chunk[1] = {1024};
    hid_t space = H5Screate_simple(1, dims, maxdims);
    hid_t plist = H5Pcreate(H5P_DATASET_CREATE);
    H5Pset_chunk(plist, 1, chunk);
    d = H5Dcreate2(file_, path.c_str(), H5T_NATIVE_DOUBLE, space, H5P_DEFAULT, plist, H5P_DEFAULT);
    H5Pclose(plist);
    H5Sclose(space);
    if (d < 0) fail("dataset " + path);
    if (!unit.empty()) {
      hid_t type = H5Tcopy(H5T_C_S1);
      H5Tset_size(type, unit.size() + 1);
      hid_t sp = H5Screate(H5S_SCALAR);
      hid_t a = H5Acreate2(d, "unit", type, sp, H5P_DEFAULT, H5P_DEFAULT);
      H5Awrite(a, type, unit.c_str());
      H5Aclose(a);
      H5Sclose(sp);
      H5Tclose(type);
    }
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
  if (H5Fflush(file_, H5F_SCOPE_GLOBAL) < 0) fail("flush");
}

void H5Output::commit() {
  if (H5Fclose(file_) < 0) {
    file_ = -1;
    fail("closing the file");
  }
  file_ = -1;
  if (std::rename(part_.c_str(), final_.c_str()) != 0)
    throw IoError("cannot rename " + part_ + " to " + final_ + ": " + std::strerror(errno));
}

}  // namespace segforce
