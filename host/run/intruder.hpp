#pragma once
// Intruder runs (Jing et al. 2020): the shear cell is sheared to steady state, then a sphere of
// diameter R d and density R_rho rho replaces the bed spheres at mid height. Tethered: a vertical
// spring -k_sp (z - z0) measures the bed force F = k_sp (z_eq - z0) + m_i g. Untethered: the
// intruder is free and rises, sinks or stays (neutral).
#include "host/run/shear.hpp"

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
};

IntruderResult run_intruder(const IntruderCase& c, const CaseReader& resolved);

}  // namespace segforce
