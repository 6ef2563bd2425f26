#include "host/io/h5_read.hpp"

namespace segforce {

H5TableReader::H5TableReader(const std::string& path) : path_(path) {
  file_ = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (file_ < 0) throw IoError("cannot open " + path + " as an HDF5 file");
}

H5TableReader::~H5TableReader() {
  if (file_ >= 0) H5Fclose(file_);
}

void H5TableReader::fail(const std::string& what) const { throw IoError(path_ + ": " + what); }

bool H5TableReader::exists(const std::string& path) const {
  if (path == "/") return true;
  // every parent must exist before H5Lexists may be asked about the child
  for (std::size_t p = path.find('/', 1); p != std::string::npos; p = path.find('/', p + 1))
    if (H5Lexists(file_, path.substr(0, p).c_str(), H5P_DEFAULT) <= 0) return false;
  return H5Lexists(file_, path.c_str(), H5P_DEFAULT) > 0;
}

bool H5TableReader::has_attr(const std::string& object, const std::string& name) const {
  if (!exists(object)) return false;
  return H5Aexists_by_name(file_, object.c_str(), name.c_str(), H5P_DEFAULT) > 0;
}

std::string H5TableReader::attr_string(const std::string& object, const std::string& name) const {
  if (!has_attr(object, name)) fail("no attribute " + object + "@" + name);
  hid_t a = H5Aopen_by_name(file_, object.c_str(), name.c_str(), H5P_DEFAULT, H5P_DEFAULT);
  hid_t type = H5Aget_type(a);
  std::string out;
  bool ok = H5Tget_class(type) == H5T_STRING && !H5Tis_variable_str(type);
  if (ok) {
    const std::size_t n = H5Tget_size(type);
    std::vector<char> buf(n + 1, '\0');
    hid_t mem = H5Tcopy(H5T_C_S1);
    H5Tset_size(mem, n);
    ok = H5Aread(a, mem, buf.data()) >= 0;
    H5Tclose(mem);
    out = buf.data();
  }
  H5Tclose(type);
  H5Aclose(a);
  if (!ok) fail("attribute " + object + "@" + name + " is not a fixed-length string");
  return out;
}

double H5TableReader::attr_number(const std::string& object, const std::string& name) const {
  if (!has_attr(object, name)) fail("no attribute " + object + "@" + name);
  hid_t a = H5Aopen_by_name(file_, object.c_str(), name.c_str(), H5P_DEFAULT, H5P_DEFAULT);
  hid_t type = H5Aget_type(a);
  const H5T_class_t cls = H5Tget_class(type);
  double v = 0;
  const bool ok = (cls == H5T_FLOAT || cls == H5T_INTEGER) && H5Aread(a, H5T_NATIVE_DOUBLE, &v) >= 0;
  H5Tclose(type);
  H5Aclose(a);
  if (!ok) fail("attribute " + object + "@" + name + " is not a number");
  return v;
}

std::vector<double> H5TableReader::numbers(const std::string& path, std::size_t* cols) const {
  if (!exists(path)) fail("no dataset " + path);
  hid_t d = H5Dopen2(file_, path.c_str(), H5P_DEFAULT);
  hid_t s = H5Dget_space(d);
  const int rank = H5Sget_simple_extent_ndims(s);
  hsize_t dims[2] = {0, 1};
  if (rank == 1 || rank == 2) H5Sget_simple_extent_dims(s, dims, nullptr);
  std::vector<double> v(rank == 2 ? dims[0] * dims[1] : dims[0]);
  const bool ok = (rank == 1 || rank == 2) &&
                  (v.empty() || H5Dread(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()) >= 0);
  H5Sclose(s);
  H5Dclose(d);
  if (!ok) fail("dataset " + path + " is not a 1-D or 2-D array of numbers");
  if (cols) *cols = rank == 2 ? dims[1] : 1;
  return v;
}

std::vector<std::string> H5TableReader::strings(const std::string& path) const {
  if (!exists(path)) fail("no dataset " + path);
  hid_t d = H5Dopen2(file_, path.c_str(), H5P_DEFAULT);
  hid_t type = H5Dget_type(d);
  hid_t s = H5Dget_space(d);
  hsize_t n = 0;
  bool ok = H5Tget_class(type) == H5T_STRING && !H5Tis_variable_str(type) && H5Sget_simple_extent_ndims(s) == 1;
  std::vector<std::string> out;
  if (ok) {
    H5Sget_simple_extent_dims(s, &n, nullptr);
    const std::size_t width = H5Tget_size(type);
    std::vector<char> buf(width * n + 1, '\0');
    hid_t mem = H5Tcopy(H5T_C_S1);
    H5Tset_size(mem, width);
    ok = n == 0 || H5Dread(d, mem, H5S_ALL, H5S_ALL, H5P_DEFAULT, buf.data()) >= 0;
    H5Tclose(mem);
    for (hsize_t i = 0; ok && i < n; ++i) {
      const char* p = buf.data() + i * width;
      std::size_t len = 0;
      while (len < width && p[len] != '\0') ++len;
      out.emplace_back(p, len);
    }
  }
  H5Sclose(s);
  H5Tclose(type);
  H5Dclose(d);
  if (!ok) fail("dataset " + path + " is not a 1-D array of fixed-length strings");
  return out;
}

}  // namespace segforce
