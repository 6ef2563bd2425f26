#pragma once
// Particle snapshots for ParaView (docs/output-format.md, "Snapshots"): one small HDF5 file per
// snapshot (positions, velocities, angular velocities, radii, kinds, contact counts, in gid
// order; optionally the contact network), each written atomically, and one XDMF file beside them
// that lists them as a time series of point clouds. ParaView opens the XDMF; a Glyph filter
// (sphere, scaled by `radius`, factor 2) draws the spheres.
#include "host/io/checkpoint.hpp"
#include "kernels/engine.hpp"

#include <string>
#include <vector>

namespace segforce {

// What a particle is, as stored in a snapshot's `kind` array.
enum ParticleKind : std::uint8_t { KIND_MOBILE = 0, KIND_FROZEN = 1, KIND_RIGID = 2, KIND_INTRUDER = 3 };

class SnapshotWriter {
 public:
  // Files go to `dir` (created when missing): snapshot_NNNNNN.h5 and NAME.xmf.
  SnapshotWriter(const std::string& dir, const std::string& name, bool contacts);
  // Writes the next snapshot of the engine at the run's clock (step, time), then rewrites the
  // XDMF file (atomically) with every snapshot so far.
  void write(const Engine& e, long step, double time);
  const std::string& xdmf_path() const { return xdmf_; }
  std::size_t count() const { return entries_.size(); }
  // The list of snapshots written, for checkpoints: after a restart the XDMF lists exactly the
  // snapshots of the run up to the checkpoint, and later ones are written again.
  void save(DriverState& s) const;
  void load(const DriverState& s);

 private:
  struct Entry {
    long step = 0;
    double time = 0;
    long particles = 0, pairs = -1;  // pairs < 0: no contact network in the file
  };
  std::string file_name(std::size_t index) const;
  void write_xdmf() const;
  std::string dir_, xdmf_;
  bool contacts_;
  std::vector<Entry> entries_;
};

}  // namespace segforce
