#pragma once
// The settling job: a polydisperse bed poured into a periodic box over a rough frozen floor
// comes to rest under gravity. Used as the README's main job until the intruder runs exist,
// and as the first stage of the shear cell.
#include "host/builder/bed.hpp"
#include "host/case/reader.hpp"
#include "host/run/run_files.hpp"

#include <string>

namespace segforce {

struct SettleCase {
  std::string name, output;
  double duration = 1.0;          // s, simulated time limit
  double sample_interval = 0.01;  // s
  double ke_stop = 1e-6;          // stop when KE per particle < ke_stop x m g d
  long load_samples = 10;         // the floor's load reported: its mean over the last this many samples
  BedGeometry bed;
  double length_d = 10, width_d = 10, height_d = 10;  // box in bed diameters (height: settled bed)
  long seed = 1;
  Material material;
  double g = 9.81;
  double dt_fraction = 0.2;  // of the Rayleigh time of the smallest sphere
  double skin_d = 0.1;       // Verlet skin in bed diameters
  double overlap_stop = 0.15;  // numerics.overlap_stop: of the smaller radius (EngineConfig::overlap_stop)
  bool progress = true;
  OutputOptions files;  // [output]: snapshots, checkpoints; restart and stop time from the CLI
  // derived
  double dt = 0;
  long particles = 0;
};

// Rayleigh time pi r sqrt(rho/G) / (0.1631 nu + 0.8766), G = Y / (2 (1 + nu)).
double rayleigh_time(double radius, double density, const Material& m);

SettleCase read_settle_case(CaseReader& r);

// bed.wall_hole of a settling or shear case, d: the widest hole rough_layer leaves in a wall.
double read_wall_hole(CaseReader& r, double polydispersity);

struct SettleResult {
  double time = 0;           // s simulated
  double wall_s = 0;         // s wall clock
  long steps = 0;
  long particles = 0;
  double kinetic_per_particle_mgd = 0;
  double contacts_per_particle = 0;
  double packing_fraction = 0;    // bulk, 2 d above the floor to 2 d below the surface
  double floor_load_ratio = 0;    // vertical force on the floor / bed weight: the mean of the last samples
  long floor_load_samples = 0;    // how many samples that mean took (SettleCase::load_samples, or fewer)
  double bed_height = 0;          // m, mean height of the top layer above the floor
  bool settled = false;
};

// `resolved`: the reader the case came from; its resolved fields are echoed into /case.
SettleResult run_settle(const SettleCase& c, const std::string& case_text, const CaseReader* resolved = nullptr);

}  // namespace segforce
