#include "host/io/snapshots.hpp"

#include "host/io/h5.hpp"
#include "host/io/run_info.hpp"

#include <cstdio>
#include <filesystem>
#include <sstream>

namespace segforce {

SnapshotWriter::SnapshotWriter(const std::string& dir, const std::string& name, bool contacts)
    : dir_(dir), xdmf_((std::filesystem::path(dir) / (name + ".xmf")).string()), contacts_(contacts) {
  std::error_code ec;
  std::filesystem::create_directories(dir_, ec);
  if (ec) throw IoError("cannot create the snapshot folder " + dir_ + ": " + ec.message());
}

std::string SnapshotWriter::file_name(std::size_t index) const {
  char buf[40];
  std::snprintf(buf, sizeof buf, "snapshot_%06zu.h5", index);
  return buf;
}

void SnapshotWriter::write(const Engine& e, long step, double time) {
  const ParticleState& s = e.state();
  const index_t n = s.size();
  const ContactNetwork net = e.contact_network(contacts_);
  auto map = Kokkos::create_mirror_view_and_copy(HostSpace(), e.index_of_gid());
  auto hx = Kokkos::create_mirror_view_and_copy(HostSpace(), s.x);
  auto hv = Kokkos::create_mirror_view_and_copy(HostSpace(), s.v);
  auto hw = Kokkos::create_mirror_view_and_copy(HostSpace(), s.w);
  auto hr = Kokkos::create_mirror_view_and_copy(HostSpace(), s.radius);
  auto hmob = Kokkos::create_mirror_view_and_copy(HostSpace(), s.mobility);
  auto hfl = Kokkos::create_mirror_view_and_copy(HostSpace(), s.flags);
  auto hsys = Kokkos::create_mirror_view_and_copy(HostSpace(), s.system);
  auto hcount = Kokkos::create_mirror_view_and_copy(HostSpace(), net.count);
  std::vector<double> x(3 * n), v(3 * n), w(3 * n), r(n);
  std::vector<std::uint8_t> kind(n);
  std::vector<std::int32_t> count(n), sys(n);
  std::vector<std::int64_t> gid(n);
  for (index_t g = 0; g < n; ++g) {
    const index_t i = map(g);
    for (int a = 0; a < 3; ++a) {
      x[3 * g + a] = hx(i, a);
      v[3 * g + a] = hv(i, a);
      w[3 * g + a] = hw(i, a);
    }
    r[g] = hr(i);
    kind[g] = (hfl(i) & FLAG_INTRUDER) ? static_cast<std::uint8_t>(KIND_INTRUDER) : static_cast<std::uint8_t>(hmob(i));
    count[g] = hcount(g);
    sys[g] = hsys(i);
    gid[g] = g;
  }
  const std::size_t index = entries_.size();
  H5Output out((std::filesystem::path(dir_) / file_name(index)).string());
  write_run_info(out, "segforce-snapshot", "snapshot");
  out.attr("/", "status", "complete");
  out.attr("/", "time", time, "s");
  out.attr_int("/", "step", step);
  out.attr_int("/", "particles", n);
  std::vector<double> lo, len;
  for (index_t k = 0; k < e.nsystems(); ++k)
    for (int a = 0; a < 3; ++a) {
      lo.push_back(e.geometry(k).lo[a]);
      len.push_back(e.geometry(k).len[a]);
    }
  out.dataset("/box/lo", lo, 3, "m");
  out.dataset("/box/length", len, 3, "m");
  out.attr("/box", "periodic", "x y (z is bounded by walls)");
  out.dataset("/particles/position", x, 3, "m");
  out.dataset("/particles/velocity", v, 3, "m/s");
  out.dataset("/particles/angular_velocity", w, 3, "rad/s");
  out.dataset("/particles/radius", r, 1, "m");
  out.dataset("/particles/kind", kind);
  out.attr("/particles", "kind_values", "0 mobile, 1 frozen (bottom wall), 2 rigid (top wall), 3 intruder");
  out.dataset("/particles/contacts", count);
  out.dataset("/particles/gid", gid);
  out.dataset("/particles/system", sys);
  Entry entry{step, time, n, -1};
  if (contacts_) {
    auto hp = Kokkos::create_mirror_view_and_copy(HostSpace(), net.pairs);
    auto hf = Kokkos::create_mirror_view_and_copy(HostSpace(), net.normal_force);
    std::vector<std::int64_t> pairs(2 * static_cast<std::size_t>(net.npairs));
    std::vector<double> fn(net.npairs);
    for (index_t p = 0; p < net.npairs; ++p) {
      pairs[2 * p] = hp(p, 0);
      pairs[2 * p + 1] = hp(p, 1);
      fn[p] = hf(p);
    }
    out.dataset("/contacts/pairs", pairs, 2);
    out.attr("/contacts/pairs", "meaning", "gid (= row of /particles) of both spheres of each touching pair");
    out.dataset("/contacts/normal_force", fn, 1, "N");
    entry.pairs = net.npairs;
  }
  out.commit();
  entries_.push_back(entry);
  write_xdmf();
}

namespace {

// One XDMF DataItem that points into an HDF5 file.
std::string item(const std::string& file, const std::string& path, long rows, int cols, const char* type,
                 int precision) {
  std::ostringstream s;
  s << "<DataItem Dimensions=\"" << rows;
  if (cols > 1) s << " " << cols;
  s << "\" NumberType=\"" << type << "\" Precision=\"" << precision << "\" Format=\"HDF\">" << file << ":" << path
    << "</DataItem>";
  return s.str();
}

std::string attribute(const char* name, const char* kind, const char* centre, const std::string& data) {
  return std::string("      <Attribute Name=\"") + name + "\" AttributeType=\"" + kind + "\" Center=\"" + centre +
         "\">" + data + "</Attribute>\n";
}

}  // namespace

void SnapshotWriter::write_xdmf() const {
  std::ostringstream x;
  x.precision(17);
  x << "<?xml version=\"1.0\" ?>\n<!DOCTYPE Xdmf SYSTEM \"Xdmf.dtd\" []>\n<Xdmf Version=\"3.0\">\n <Domain>\n"
    << "  <Grid Name=\"segforce\" GridType=\"Collection\" CollectionType=\"Temporal\">\n";
  for (std::size_t k = 0; k < entries_.size(); ++k) {
    const Entry& e = entries_[k];
    const std::string f = file_name(k);
    const std::string geometry =
        "      <Geometry GeometryType=\"XYZ\">" + item(f, "/particles/position", e.particles, 3, "Float", 8) +
        "</Geometry>\n";
    const bool net = e.pairs >= 0;
    x << "   <Grid Name=\"step_" << e.step << "\" GridType=\"" << (net ? "Collection\" CollectionType=\"Spatial" : "Uniform")
      << "\">\n    <Time Value=\"" << e.time << "\"/>\n";
    if (net) x << "    <Grid Name=\"particles\" GridType=\"Uniform\">\n";
    x << "      <Topology TopologyType=\"Polyvertex\" NumberOfElements=\"" << e.particles
      << "\" NodesPerElement=\"1\"/>\n"
      << geometry
      << attribute("velocity", "Vector", "Node", item(f, "/particles/velocity", e.particles, 3, "Float", 8))
      << attribute("angular_velocity", "Vector", "Node",
                   item(f, "/particles/angular_velocity", e.particles, 3, "Float", 8))
      << attribute("radius", "Scalar", "Node", item(f, "/particles/radius", e.particles, 1, "Float", 8))
      << attribute("kind", "Scalar", "Node", item(f, "/particles/kind", e.particles, 1, "UChar", 1))
      << attribute("contacts", "Scalar", "Node", item(f, "/particles/contacts", e.particles, 1, "Int", 4))
      << attribute("gid", "Scalar", "Node", item(f, "/particles/gid", e.particles, 1, "Int", 8));
    if (net) {
      // ParaView's XDMF reader fails on an empty topology: a snapshot without contacts gets one
      // zero-length segment at particle 0 with force 0, written inline (its HDF5 file stays empty).
      const bool none = e.pairs == 0;
      const std::string pairs = none ? "<DataItem Dimensions=\"1 2\" NumberType=\"Int\" Precision=\"8\" "
                                       "Format=\"XML\">0 0</DataItem>"
                                     : item(f, "/contacts/pairs", e.pairs, 2, "Int", 8);
      const std::string force = none ? "<DataItem Dimensions=\"1\" NumberType=\"Float\" Precision=\"8\" "
                                       "Format=\"XML\">0</DataItem>"
                                     : item(f, "/contacts/normal_force", e.pairs, 1, "Float", 8);
      x << "    </Grid>\n    <Grid Name=\"contacts\" GridType=\"Uniform\">\n"
        << "      <Topology TopologyType=\"Polyline\" NumberOfElements=\"" << (none ? 1 : e.pairs)
        << "\" NodesPerElement=\"2\">" << pairs << "</Topology>\n"
        << geometry << attribute("normal_force", "Scalar", "Cell", force) << "    </Grid>\n";
    }
    x << "   </Grid>\n";
  }
  x << "  </Grid>\n </Domain>\n</Xdmf>\n";
  write_text_file(xdmf_, x.str());
}

void SnapshotWriter::save(DriverState& s) const {
  std::vector<std::int64_t> steps, particles, pairs;
  std::vector<double> times;
  for (const Entry& e : entries_) {
    steps.push_back(e.step);
    times.push_back(e.time);
    particles.push_back(e.particles);
    pairs.push_back(e.pairs);
  }
  s.integers["snapshots.step"] = steps;
  s.integers["snapshots.particles"] = particles;
  s.integers["snapshots.pairs"] = pairs;
  s.reals["snapshots.time"] = times;
}

void SnapshotWriter::load(const DriverState& s) {
  entries_.clear();
  auto get = [&](const auto& m, const char* key) {
    auto it = m.find(key);
    if (it == m.end()) throw IoError(std::string("the checkpoint has no driver field ") + key);
    return it->second;
  };
  const auto steps = get(s.integers, "snapshots.step");
  const auto particles = get(s.integers, "snapshots.particles");
  const auto pairs = get(s.integers, "snapshots.pairs");
  const auto times = get(s.reals, "snapshots.time");
  if (particles.size() != steps.size() || pairs.size() != steps.size() || times.size() != steps.size())
    throw IoError("the checkpoint's snapshot list is damaged (fields of different lengths)");
  for (std::size_t k = 0; k < steps.size(); ++k)
    entries_.push_back({static_cast<long>(steps[k]), times[k], static_cast<long>(particles[k]),
                        static_cast<long>(pairs[k])});
  if (!entries_.empty()) write_xdmf();
}

}  // namespace segforce
