#pragma once
// The shear cell of Jing et al. (2020): a polydisperse bed between rough walls, periodic in x
// and y, sheared by the top wall moving at u_w = gammadot H under the servo load P0 and by the
// stabilising force, with z-profiles of velocity, packing fraction and stress.
#include "host/builder/bed.hpp"
#include "host/case/reader.hpp"
#include "host/control/controller.hpp"
#include "host/run/run_files.hpp"

#include <memory>
#include <string>
#include <vector>

namespace segforce {

struct ShearCase {
  std::string name, output;
  double settle_time = 0.5;       // s, loading under P0 before the shear starts
  double pour_speed = 0.5;        // m/s, fall speed of the pour while loading (drag m g / pour_speed; 0: none)
  double shear_time = 2.0;        // s
  double sample_interval = 0.01;  // s, time series
  double profile_interval = 0.01; // s, profile samples
  bool progress = true;
  BedGeometry bed;
  double length_d = 30, width_d = 10, height_d = 30;  // box in d; height between the walls
  long seed = 1;
  Material material;
  double g = 9.81;
  double pressure = 600;     // P0, Pa
  double gammadot = 10;      // 1/s
  double tau_s = 0.02;       // s, stabilising-force time constant
  double ramp_time = 0.1;    // s, u_w and the stabilising rate grow linearly to full over this
  bool stabilise = true;
  double wall_mass_factor = 1;     // lid mass in units of the mass of its spheres
  double wall_damping_time = 0.005;  // s
  double wall_max_speed = 0.2;       // m/s
  double dt_fraction = 0.2;
  double skin_d = 0.1;
  // numerics.overlap_stop: a system stops (fails) when its largest overlap exceeds this fraction
  // of the smaller radius of its pair (EngineConfig::overlap_stop)
  double overlap_stop = 0.15;
  // numerics.force_scheme: "automatic" (scatter on CPUs, gather on GPUs), "gather", "pair-once", "sliced" or "scatter" (kernels/contact_forces.hpp:
  // the same trajectory, a different speed)
  ForceScheme force_scheme = ForceScheme::automatic;
  // numerics.sheared_frame: the rebuild test measures displacements from the lid's affine field
  // (EngineConfig::sheared_frame; the same trajectory, fewer rebuilds)
  bool sheared_frame = true;
  // numerics.skin_follows_dt: in a batch of members of several time steps (a campaign's phase B)
  // a system of a larger dt than most of the batch's spheres have gets skin_d d x its dt / theirs,
  // so that the systems whose spheres move farther per step do not set the rebuild pace of all
  // (measure_intruders, pace_skins; the same trajectory, fewer rebuilds); false: every system skin_d d
  bool skin_follows_dt = true;
  // numerics.skin_speed_exponent (with skin_follows_dt): a system's pace is dt u_w^a, u_w its lid's
  // speed, instead of dt alone, so that members of faster lids in one batch (--batch-speed-ratio)
  // get larger skins rather than setting the pace of all; 0: dt alone (pace_skins)
  double skin_speed_exponent = 2.0 / 3.0;
  double slab_d = 1.0;        // profile slab height, d
  double bulk_margin_d = 3.0; // bulk region: this far from either wall, d
  OutputOptions files;        // [output]: snapshots, checkpoints; restart and stop time from the CLI
  // derived
  double dt = 0;
  long particles = 0;
};

ShearCase read_shear_case(CaseReader& r);

// numerics.force_scheme's names (as read_shear_case allows them) to the engine's scheme.
ForceScheme force_scheme_of(const std::string& name);

// The engine settings of a shear cell (time step, skin, force scheme): one for run_shear and
// for the intruder phases, so that a case runs with the same engine in both.
EngineConfig engine_config(const ShearCase& c);

// The cell before any step: bottom wall (FROZEN, centre plane z = 0), a loose pour of bed
// spheres, and the top wall (RIGID) above it, plus what the servo needs to know.
struct ShearCell {
  SystemSpec spec;
  double z_wall = 0;     // m, centre plane of the top wall's first layer
  double wall_mass = 0;  // kg, mass of the top wall's spheres
};
ShearCell build_shear_cell(const ShearCase& c, std::mt19937_64& rng);

// About when the loading's lid reaches the bed, s: it starts above the pour, (z_wall - H) above
// its loaded height, and comes down at the servo's free speed P0 L W tau_w / M, at most
// wall_max_speed. A loading (run.settle_time) shorter than this starts the shear with the lid in
// the air, which then lands on the bed while moving at u_w.
double lid_landing_time(const ShearCase& c, const ShearCell& cell);

// The lid's speed in the shear, u_w = gammadot H, m/s: what the campaign planner bounds per batch
// (--batch-speed-ratio) and pace_skins scales the skins by.
inline double lid_speed(const ShearCase& c) { return c.gammadot * c.height_d * c.bed.d; }

// The warning for a loading too short for its lid (lid_landing_time), or empty.
std::string short_loading_warning(const ShearCase& c, const ShearCell& cell);

// The start of the shear of a case: from the end of the loading, over shear.ramp_time.
ShearRamp shear_ramp(const ShearCase& c);

// Servo parameters of a case (gammadot = 0 while loading; u_w ramped in by `ramp`).
ServoWallTerm::Params servo_params(const ShearCase& c, double wall_mass, bool shearing, ShearRamp ramp = {});

// The terms of cell s in one phase: gravity and the servo lid `lid`; while loading, the pour's
// drag (run.pour_speed); while shearing, the stabilising force, ramped in like the lid by `ramp`.
void add_cell_terms(Controller& ctl, index_t s, const ShearCase& c, bool shearing, std::unique_ptr<ServoWallTerm> lid,
                    ShearRamp ramp = {});

// The controller of one phase of the cell (add_cell_terms, the shear ramped in from the end of the
// loading), the lid at height z_wall with vertical velocity vz. `servo` is set to the lid's term.
Controller shear_controller(const ShearCase& c, double wall_mass, bool shearing, double z_wall, double vz,
                            ServoWallTerm*& servo);

// The lid check, beside the engine's floor check: a mobile sphere whose centre is above the
// centre plane of the lid's first layer (z_lid, ServoWallTerm::height) has passed through the
// lid. Its message (a lost particle, naming the fields that let it through), or empty.
std::string lid_crossing(double z_max_mobile, double z_lid, long step, long system);

struct ShearProfiles {
  std::vector<double> z, phi, ux, sigma_xx, sigma_yy, sigma_zz, sigma_xz, inertial_number, mu, count;
};

struct ShearResult {
  double wall_s = 0;
  long steps = 0, particles = 0;
  double mean_wall_force_ratio = 0;  // time-averaged bed force on the lid / (P0 L W), shear phase
  double mean_gap = 0;               // m, wall-to-wall height H, shear phase
  double steady_from = 0;            // s, from when kinetic energy and gap are steady (detector)
  bool steady_before_averaging = false;  // steady_from <= start of the averaging window
  double velocity_slope = 0;         // bulk du_x/dz / gammadot
  double velocity_r2 = 0;            // linearity of the bulk profile
  double stabilising_mean = 0;       // mean stabilising force per particle / (m g), shear phase
  double bulk_phi = 0, bulk_mu = 0, bulk_inertial = 0;
  // x forces on the walls (contacts only) and the total stabilising force, time-averaged over
  // the averaging window, N. In steady state they sum to zero (x-momentum balance).
  double top_wall_fx = 0, bottom_wall_fx = 0, stabilising_fx = 0;
  // Per profile sample, bulk values (for error bars by blocking): mu, phi, I.
  std::vector<double> sample_bulk_mu, sample_bulk_phi, sample_bulk_inertial;
  ShearProfiles profiles;
};

ShearResult run_shear(const ShearCase& c, const CaseReader& resolved);

}  // namespace segforce
