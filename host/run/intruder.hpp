#pragma once
// Intruder runs (Jing et al. 2020): the shear cell is sheared to steady state, then a sphere of
// diameter R d and density R_rho rho replaces the bed spheres at mid height. Tethered: a vertical
// spring -k_sp (z - z0) measures the bed force F = k_sp (z_eq - z0) + m_i g. Untethered: the
// intruder is free and rises, sinks or stays (neutral).
#include "host/io/checkpoint.hpp"
#include "host/io/h5.hpp"
#include "host/measure/stats.hpp"
#include "host/run/progress.hpp"
#include "host/run/shear.hpp"

#include <functional>
#include <string>
#include <vector>

namespace segforce {

struct IntruderCase {
  ShearCase shear;                 // the cell; run.settle_time + run.shear_time is the pre-shear
  double size_ratio = 2;           // R = d_i / d
  double density_ratio = 1;        // R_rho = rho_i / rho
  double friction = 0.5;           // mu_i (intruder-bed pairs take the smaller of mu_i and mu)
  bool tethered = true;
  double spring = 20;              // k_sp in m_i g / d
  double measure_time = 10;        // s, time limit of the measurement
  double settle_in_time = 0.5;     // s, after insertion and before samples count (the spring-mass
                                   // relaxation and the bed's rearrangement around the intruder)
  double min_time = 1;             // s, of counted samples before the stop criterion is looked at
  double target_rel_error = 0.05;  // stop when u(F) / |F| falls below this (tethered)
  double sample_interval = 0.001;  // s, intruder height samples
  double neutral_threshold = 3;    // d, untethered: |mean displacement| below it is neutral
  double shell = 1;                // d, N_n counts centres within (shell + R/2) d
  double repack_below = 0.9;       // phase B of a batch: rebuild the engine without the finished
                                   // members' systems once the running ones hold fewer than this
                                   // fraction of its spheres (0: never; the batch's first case's
                                   // value counts). Speed only: results are the same bit for bit.
  // derived
  double width_d = 0, length_d = 0;  // box after the widening rule
};

IntruderCase read_intruder_case(CaseReader& r);

// Tethered runs fill the force fields (z_eq .. f_over_buoyancy_err); untethered runs fill
// mean_displacement and classification instead and leave the force fields 0. The output file
// and `segforce summary` carry only the fields of the run's mode.
struct IntruderResult {
  std::string mode;         // "tethered" or "untethered"
  std::string stop_reason;  // "target uncertainty reached" / "time limit"
  double intruder_mass = 0, intruder_volume = 0;  // kg, m^3
  double z0 = 0;                                  // m
  double settle_in_time = 0;                      // s, discarded after insertion
  double measured_time = 0;                       // s, counted samples (after the settle-in)
  long removed_spheres = 0;                       // bed spheres the intruder replaced
  long samples = 0;
  double z_eq = 0, z_eq_err = 0, z_eq_err_blocking = 0;  // m
  double force = 0, force_err = 0;                       // N
  double f_over_mg = 0, f_over_mg_err = 0;
  double f_over_buoyancy = 0, f_over_buoyancy_err = 0;  // F / (phi rho g V_i)
  double phi = 0, phi_err = 0;                           // bulk, measured before insertion
  double contact_ratio = 0, contact_ratio_err = 0;       // <N_c / N_n>
  // x lag behind the stabilising target gammadot z, m/s: the bed's (bulk) and the intruder's
  // slip through it (intruder lag - bed lag; > 0: the intruder moves slower than the bed). The
  // stabilising force turns an x force mismatch into a slip ~ tau_s, and a slip in shear into a
  // lift: the diagnostic of a tau_s dependence.
  double bed_lag = 0, slip = 0, slip_err = 0;
  double mean_displacement = 0;                          // m, untethered: <z - z0>
  std::string classification;                            // untethered: rise / sink / neutral
  double wall_s = 0;
  long particles = 0;
  std::string error;  // batched phases only: why this member's system failed (no results then)
};

IntruderResult run_intruder(const IntruderCase& c, const CaseReader& resolved);

// --- The phases of run_intruder, for one case or for a batch of cases in one engine ---------
// run_intruder is shear_beds, measure_intruders and write_intruder_output for a batch of one;
// the campaign runner (host/campaign/) batches many. The systems of an engine are independent
// (kernels/engine.hpp: a system's trajectory does not change by one bit with its batch), so a
// case gives the same results alone and in any batch.

// Phase A result: one bed loaded and sheared without the intruder.
struct ShearedBed {
  ShearCell cell;                   // as built; phase B starts from its walls and box
  std::vector<ParticleSpec> state;  // every particle after the shear, in gid order
  double z_wall = 0, vz_wall = 0;   // servo at the end: top wall height (m), vertical speed (m/s)
  MeanError phi;                    // bulk packing fraction (blocking over the profile samples)
  std::string error;                // non-empty: this bed's system failed; no state
};

// The skins of an engine's systems when they step with several time steps or lid speeds
// (numerics.skin_follows_dt; phase B's systems, and phase A's beds of several lid speeds, shear_beds):
// each system's pace is p_s = dt_s u_s^a, with u_s its lid's speed (lid_speed)
// (`speeds`, m/s, one per system; empty, or a speed not above 0: dt_s alone) and a the exponent
// (numerics.skin_speed_exponent). A system of a larger pace than p_ref, the pace that holds the
// most spheres, gets config.skin x p_s / p_ref (as far as largest_skin allows), so that it needs a
// rebuild about as often as the reference systems rather than setting the pace for all (its
// spheres move farther per step); the others keep config.skin. One pace: nothing changes. The
// trajectories do not depend on the skins. dt scales a step's displacements exactly; the lid's
// speed only roughly (bench/RESULTS.md: at one dt, lids of 2 and 4 times the speed rebuilt 1.44
// and 2.5 times as often, which a = 2/3 covers and a = 1/2 does not).
void pace_skins(std::vector<SystemSpec>& specs, const EngineConfig& config, const std::vector<double>& speeds = {},
                double speed_exponent = 0);

// Whether two cases can share an engine in phase B (measure_intruders): the same skin, force
// scheme, rebuild frame, skin_follows_dt, skin_speed_exponent and bed material; their time steps
// may differ (each system steps with its own, SystemSpec::dt). The intruder materials must also fit the engine's material table
// (kMaxMaterials - 1 distinct intruder frictions).
bool can_share_measurement(const ShearCase& a, const ShearCase& b);
// Whether two beds can share an engine in phase A (shear_beds): can_share_measurement, and the
// same dt and the same steps of loading, shear and profiles.
bool can_share_engine(const ShearCase& a, const ShearCase& b);

// How run_intruder checkpoints its batch of one inside the phases; campaigns pass none (they
// resume by finished member), and then a stop request ends a phase with RunInterrupted and no
// checkpoint. The run's clock goes through both phases: phase B's step k is step
// n_A + k of the run (n_A the steps of phase A), its time settle_time + shear_time + k dt.
struct PhaseHooks {
  using Save = std::function<void(DriverState&)>;  // fills the phase's driver fields
  // Before the first step of a fresh phase A (the snapshot at t = 0).
  std::function<void(const Engine&)> start;
  // After every step of the run's clock (RunFiles::after_step: snapshots, checkpoints, stops).
  std::function<void(const Engine&, long step, double time, const Save&)> after_step;
  // After phase B's last step, once every member's `done` was called (RunFiles::finish).
  std::function<void(const Engine&, long step, double time, const Save&)> finish;
  // Continue the phase from this checkpoint of it: its engine and the phase's driver fields.
  const Checkpoint* restart = nullptr;
};

// Phase A for beds that can share an engine (throws std::invalid_argument otherwise). A bed whose
// system fails gets `error` and the others go on.
// `rebuilds`, if given, receives the number of the phase's steps that rebuilt the neighbour list.
std::vector<ShearedBed> shear_beds(const std::vector<ShearCase>& beds, Progress& progress,
                                   const PhaseHooks& hooks = {}, long* rebuilds = nullptr);

struct IntruderSeries {
  std::vector<double> time, z, contact_ratio;  // s (from the end of the settle-in), m, N_c / N_n
  std::vector<double> wall_height;             // m, the lid at each height sample
  // x lag behind gammadot z, m/s, every 10th sample: the intruder's and the bulk bed's
  std::vector<double> lag_intruder, lag_bed;
};

// Called once per member, as soon as it has finished (target uncertainty reached, time limit, or
// failure: result.error set). Its system keeps stepping, ignored, until the batch is done or
// the engine is repacked without it (IntruderCase::repack_below).
using IntruderDone = std::function<void(std::size_t member, const IntruderResult&, const IntruderSeries&)>;

// Phase B: inserts each case's intruder into its bed (beds[k] for cases[k]; beds may repeat) and
// measures all of them in one engine. Cases must share an engine (can_share_engine) and use at
// most kMaxMaterials - 1 distinct intruder frictions. On a restart (hooks.restart) only the
// beds' cells are used (box, walls, lid mass): the particles, the lid and every member's
// measurement come from the checkpoint, and members that had finished there are `done` at once.
// What phase B's engine did: steps, particle-steps (the spheres the engine held at each step,
// which repacks reduce) and repacks.
struct PhaseBStats {
  long steps = 0;
  double particle_steps = 0;
  int repacks = 0;
  long rebuilds = 0;  // steps that rebuilt the neighbour list
};

std::vector<IntruderResult> measure_intruders(const std::vector<const IntruderCase*>& cases,
                                              const std::vector<const ShearedBed*>& beds, Progress& progress,
                                              const IntruderDone& done = {}, const PhaseHooks& hooks = {},
                                              PhaseBStats* stats = nullptr);

// The output file of a campaign member (run metadata, resolved case, series, results); `extra`
// adds to it before the commit. run_intruder writes the same into its RunFiles result.
void write_intruder_output(const IntruderCase& c, const IntruderResult& res, const IntruderSeries& series,
                           const CaseReader& resolved, const std::function<void(H5Output&)>& extra = {});

}  // namespace segforce
