// The shear cell (host/run/shear.cpp): a bed of polydisperse frictional spheres (paper material,
// mu_p = 0.5) between rough walls, periodic in x and y, loaded by a servo-controlled lid at P0
// and sheared by the lid moving at gammadot H, with or without the stabilising force
// F_x = (m / tau_s) (gammadot z - u_x) (host/control/controller.hpp).
//
// Cost. ctest runs every TEST in its own process (and twice: 1 and 2 threads), so a run shared
// by several TESTs would be repeated. Each shear run therefore belongs to exactly one TEST: the
// four stabilised runs (P0 = 600, 3000 Pa x gammadot = 5, 10 1/s) are checked for the servo,
// the velocity profile, sigma_zz, x-momentum and the rheology in one TEST, labelled per check;
// the unstabilised control and a stiffer stabilisation (tau_s = 0.005 s) are a second TEST.
// Six runs of 453 spheres in 7 d x 6 d x 10 d, 1.1 s each (62,000 steps): about 40-50 s of CPU
// at 1 thread. Trajectories are bitwise independent of the thread count (docs/physics.md), so
// every number printed is the same at 1 and 2 threads.
//
// Statistics. Averages cover the second half of the shear phase (0.4 s; host/run/shear.cpp).
// mean_wall_force_ratio averages the servo's force reading over every step of that window, so
// the servo law fixes it to P0 L W up to end terms below 0.1 %; the 10 ms series in the output
// file fluctuates by 7-20 % of P0 L W per sample, and its mean (standard error with the lag-1
// autocorrelation, AR(1), or by blocking) must agree. The profile statistics are noisier: one
// 1 d slab of sigma_zz scatters by 2-3 % in 0.4 s, so the sigma_zz check is on the mean over
// the 16 bulk slabs of the four runs.
//
// Workaround for shear.cpp (see the report of this test's author): the lid is created
// overlapping the top of the loose pour (z_wall = top of the pour + 0.6 d, radii up to 0.55 d),
// so the first diagnostics check (which stopped above 5 % overlap, the limit until 2026-12-25;
// now numerics.overlap_stop, 15 %) must not come before the overlaps have relaxed:
// sample_interval = 10 ms (1 ms stopped every run at step 56; 5 ms stopped some seeds, depending
// on the loading).
#include "host/case/reader.hpp"
#include "host/run/shear.hpp"

#include <gtest/gtest.h>
#include <hdf5.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <vector>

namespace {

namespace fs = std::filesystem;
using segforce::CaseError;
using segforce::CaseReader;
using segforce::ShearCase;
using segforce::ShearResult;

constexpr double kHeightD = 10;  // requested wall-to-wall height, d
constexpr double kMarginD = 3;   // numerics.bulk_margin (default)

struct ShearRun {
  std::string tag;
  double p0 = 0, gammadot = 0;
  ShearCase c;
  ShearResult r;
  std::vector<double> ratio;  // instantaneous lid force / (P0 L W), averaging window
};

std::vector<double> read_dataset(hid_t file, const char* path) {
  std::vector<double> v;
  const hid_t d = H5Dopen2(file, path, H5P_DEFAULT);
  if (d < 0) return v;
  const hid_t s = H5Dget_space(d);
  if (H5Sget_simple_extent_ndims(s) == 1) {
    hsize_t n = 0;
    H5Sget_simple_extent_dims(s, &n, nullptr);
    v.resize(n);
    if (H5Dread(d, H5T_NATIVE_DOUBLE, H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()) < 0) v.clear();
  }
  H5Sclose(s);
  H5Dclose(d);
  return v;
}

std::string shear_toml(double p0, double gammadot, bool stabilise, double tau_s) {
  char buf[1024];
  std::snprintf(buf, sizeof buf,
                "[run]\nsettle_time = 0.3\nshear_time = 0.8\nsample_interval = 0.01\nprofile_interval = 0.001\n"
                "progress = false\n"
                "[bed]\nlength = 7\nwidth = 6\nheight = %g\nseed = 2\n"
                "[shear]\npressure = %g\ngammadot = %g\nstabilise = %s\ntau_s = %g\n",
                kHeightD, p0, gammadot, stabilise ? "true" : "false", tau_s);
  return buf;
}

// Runs one case, reads the lid-force series of the averaging window back from the output file
// and removes the file.
ShearRun shear_run(double p0, double gammadot, bool stabilise, double tau_s = 0.02) {
  ShearRun run;
  char tag[128];
  std::snprintf(tag, sizeof tag, "P0=%g Pa, gammadot=%g 1/s, %s", p0, gammadot,
                stabilise ? (tau_s == 0.02 ? "tau_s=0.02 s" : "tau_s=0.005 s") : "no stabilising force");
  run.tag = tag;
  run.p0 = p0;
  run.gammadot = gammadot;
  CaseReader reader = CaseReader::from_string(shear_toml(p0, gammadot, stabilise, tau_s), "shear_test.toml");
  run.c = segforce::read_shear_case(reader);
  run.c.progress = false;
  char name[96];
  std::snprintf(name, sizeof name, "segforce_test_shear_%g_%g_%d_%g.h5", p0, gammadot, stabilise ? 1 : 0, tau_s);
  run.c.output = (fs::temp_directory_path() / name).string();
  fs::remove(run.c.output);
  run.r = segforce::run_shear(run.c, reader);
  const hid_t f = H5Fopen(run.c.output.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (f >= 0) {
    const auto t = read_dataset(f, "/timeseries/time");
    const auto y = read_dataset(f, "/timeseries/wall_force_ratio");
    const auto sh = read_dataset(f, "/timeseries/shearing");
    // The largest overlap at each sample, over the smaller radius of its pair. Reference (Hertz,
    // a lower bound): the lid carries P0 L W; the bed spheres touching it are at least 2 r_min
    // apart across it (each covers pi r_min^2), and on its rough surface each may touch up to 3
    // lid spheres, so some contact carries F >= P0 pi r_min^2 / 3, taken at half that for the
    // servo's fluctuation at one sample. Two spheres of at most r_max (R* <= r_max / 2) overlap
    // under F by delta >= (3 F / (4 Y* sqrt(r_max / 2)))^(2/3), and delta / r_max or more of
    // the smaller radius.
    const auto ov = read_dataset(f, "/timeseries/max_overlap_ratio");
    EXPECT_EQ(ov.size(), t.size());
    const double r_min = 0.5 * run.c.bed.d * (1 - run.c.bed.polydispersity);
    const double r_max = 0.5 * run.c.bed.d * (1 + run.c.bed.polydispersity);
    const double nu = run.c.material.poisson_ratio;
    const double y_star = run.c.material.youngs_modulus / (2 * (1 - nu * nu));
    const double force = 0.5 * p0 * M_PI * r_min * r_min / 3;
    const double bound = std::pow(3 * force / (4 * y_star * std::sqrt(r_max / 2)), 2.0 / 3.0) / r_max;
    double sum = 0;
    int n = 0;
    for (std::size_t k = 0; k < ov.size() && k < sh.size(); ++k)
      if (sh[k] > 0.5 && t[k] >= run.c.settle_time + 0.5 * run.c.shear_time) {
        EXPECT_GT(ov[k], bound) << "sample " << k << " of the sheared bed at P0 = " << p0;
        sum += ov[k];
        ++n;
      }
    EXPECT_GT(n, 10);
    std::printf("[shear] max overlap, mean over the second half of the shear: %.2f %% (Hertz bound %.3f %%)\n",
                n ? 100 * sum / n : 0.0, 100 * bound);
    const double t_avg = run.c.settle_time + 0.5 * run.c.shear_time;  // as in run_shear
    for (std::size_t k = 0; k < t.size() && k < y.size() && k < sh.size(); ++k)
      if (sh[k] > 0.5 && t[k] >= t_avg) run.ratio.push_back(y[k]);
    H5Fclose(f);
  }
  fs::remove(run.c.output);
  const auto& R = run.r;
  std::printf("[shear] %s: %ld steps in %.1f s; force ratio %.4f, gap %.3f d, slope %.3f (r2 %.4f), stab/W %.3f, "
              "phi %.4f, mu %.4f, I %.4f; fx top %.4f bottom %.4f stab %.4f N\n",
              run.tag.c_str(), R.steps, R.wall_s, R.mean_wall_force_ratio, R.mean_gap / run.c.bed.d, R.velocity_slope,
              R.velocity_r2, R.stabilising_mean, R.bulk_phi, R.bulk_mu, R.bulk_inertial, R.top_wall_fx,
              R.bottom_wall_fx, R.stabilising_fx);
  if (std::getenv("SEGFORCE_TEST_VERBOSE"))
    for (std::size_t k = 0; k < R.profiles.z.size(); ++k)
      std::printf("  z = %5.2f d  phi %.3f  u_x %.4f m/s  sigma_zz %7.1f  sigma_xz %7.1f Pa  mu %.3f\n",
                  R.profiles.z[k] / run.c.bed.d, R.profiles.phi[k], R.profiles.ux[k], R.profiles.sigma_zz[k],
                  R.profiles.sigma_xz[k], R.profiles.mu[k]);
  return run;
}

// Mean of a time series and two standard errors: with the effective sample size of an AR(1)
// process, n (1 - rho_1) / (1 + rho_1) (rho_1 >= 0 taken, so anticorrelation never shrinks it), and
// by blocking (Flyvbjerg & Petersen, J. Chem. Phys. 91, 461, 1989): the largest naive error of
// the block means over block lengths 1, 2, 4, ... that leave at least 8 blocks (conservative when
// the series is correlated over many samples, as the 1 ms profile samples are).
struct MeanSE {
  double mean = 0, se_ar1 = 0, se_block = 0, sd = 0, rho1 = 0;
  std::size_t n = 0;
};
MeanSE mean_se(const std::vector<double>& x) {
  MeanSE m;
  m.n = x.size();
  if (m.n < 8) return m;
  for (double v : x) m.mean += v;
  m.mean /= m.n;
  double s2 = 0, c1 = 0;
  for (std::size_t k = 0; k < m.n; ++k) s2 += (x[k] - m.mean) * (x[k] - m.mean);
  for (std::size_t k = 1; k < m.n; ++k) c1 += (x[k] - m.mean) * (x[k - 1] - m.mean);
  m.rho1 = s2 > 0 ? c1 / s2 : 0;
  m.sd = std::sqrt(s2 / (m.n - 1));
  const double r = std::clamp(m.rho1, 0.0, 0.99);
  m.se_ar1 = m.sd / std::sqrt(static_cast<double>(m.n)) * std::sqrt((1 + r) / (1 - r));
  for (std::size_t b = 1; m.n / b >= 8; b *= 2) {
    const std::size_t nb = m.n / b;
    std::vector<double> blocks(nb, 0.0);
    for (std::size_t i = 0; i < nb * b; ++i) blocks[i / b] += x[i] / b;
    double bm = 0, bs = 0;
    for (double v : blocks) bm += v / nb;
    for (double v : blocks) bs += (v - bm) * (v - bm);
    m.se_block = std::max(m.se_block, std::sqrt(bs / (nb - 1) / nb));
  }
  return m;
}

bool in_bulk(const ShearRun& run, std::size_t k) {
  const auto& P = run.r.profiles;
  const double dz = P.z[1] - P.z[0], d = run.c.bed.d;
  return P.z[k] - 0.5 * dz >= kMarginD * d && P.z[k] + 0.5 * dz <= run.r.mean_gap - kMarginD * d;
}

// sigma_zz(z) / (P0 + weight of the bed above z): the weight from the packing-fraction profile,
// rho g dz (phi_k / 2 + sum_{j > k} phi_j) (half of the slab's own weight lies above its centre).
std::vector<double> sigma_zz_ratio_in_bulk(const ShearRun& run) {
  const auto& P = run.r.profiles;
  const double dz = P.z[1] - P.z[0];
  const double rg = run.c.bed.density * run.c.g;
  std::vector<double> out;
  for (std::size_t k = 0; k < P.z.size(); ++k) {
    if (!in_bulk(run, k)) continue;
    double above = 0.5 * P.phi[k];
    for (std::size_t j = k + 1; j < P.z.size(); ++j) above += P.phi[j];
    out.push_back(P.sigma_zz[k] / (run.p0 + rg * dz * above));
  }
  return out;
}

// Checks (a)-(c) of the velocity profile (see the TEST below); returns the slope tolerance.
double check_profile_follows_the_stabilising_force(const ShearRun& run) {
  const auto& P = run.r.profiles;
  std::vector<double> zb, lag;
  for (std::size_t k = 0; k < P.z.size(); ++k)
    if (in_bulk(run, k)) {
      zb.push_back(P.z[k]);
      lag.push_back(run.gammadot * P.z[k] - P.ux[k]);
    }
  EXPECT_GE(zb.size(), 4u) << "bulk slabs";
  if (zb.size() < 2) return 0;
  const double lag_mean = run.c.tau_s * run.c.g * run.r.stabilising_mean;
  const double tol = 2 * lag_mean / (run.gammadot * (zb.back() - zb.front()));
  std::printf("[shear] velocity %s: slope %.3f (tolerance %.3f), r2 %.4f; lag in the bulk / mean lag (%.4f m/s):",
              run.tag.c_str(), run.r.velocity_slope, tol, run.r.velocity_r2, lag_mean);
  for (std::size_t k = 0; k < zb.size(); ++k) {
    std::printf(" %.2f", lag[k] / lag_mean);
    EXPECT_GE(lag[k], 0) << "bulk runs ahead of gammadot z at z = " << zb[k] / run.c.bed.d << " d";
  }
  std::printf("\n");
  EXPECT_NEAR(run.r.velocity_slope, 1.0, tol) << "bulk du/dz / gammadot";
  EXPECT_GE(run.r.velocity_r2, 0.9) << "bulk profile not linear";
  return tol;
}

// ---------------------------------------------------------------------------------------------
// The four stabilised runs.
TEST(ShearCell, SteadyShearAtTwoPressuresAndTwoRates) {
  std::vector<ShearRun> runs;
  for (double p0 : {600.0, 3000.0})
    for (double gd : {10.0, 5.0}) runs.push_back(shear_run(p0, gd, true));
  const ShearRun& a600_10 = runs[0];
  const ShearRun& a3000_10 = runs[2];
  const ShearRun& a3000_5 = runs[3];

  // 1. Servo. The lid obeys M dv/dt = F_bed - P0 L W - (M / tau_w) v, so over a window T
  //    <F_bed> = P0 L W + (M dv + (M / tau_w) dH) / T: with the gap steady (dH of a few 0.01 d)
  //    the end terms are below 0.1 % and the time-averaged bed force is P0 L W (ratio 1 within
  //    2 %). The 10 ms samples of the same force in the output file must have a mean within 3 SE
  //    of it (SE the larger of the AR(1) and blocking estimates; 1-4 % here).
  //    Gap: the particle count was set for a mean packing 0.57 between the walls' centre
  //    planes (read_shear_case); a dense flow (bulk phi 0.55-0.62) with a looser layer at each
  //    wall (0.5-1.5 d in all) and the size bias of random insertion (a few % smaller spheres)
  //    gives 0.9 H0 < H < 1.2 H0; the gap and kinetic energy must be steady before the window.
  for (const ShearRun& run : runs) {
    SCOPED_TRACE(run.tag);
    const MeanSE m = mean_se(run.ratio);
    ASSERT_GE(m.n, 35u) << "the averaging window should hold 40 lid-force samples";
    const double se = std::max(m.se_ar1, m.se_block);
    std::printf("[shear] servo %s: ratio %.4f; 10 ms samples %.4f +- %.4f (AR(1) %.4f, blocks %.4f; sd %.3f, rho1 %.2f, "
                "n %zu)\n",
                run.tag.c_str(), run.r.mean_wall_force_ratio, m.mean, se, m.se_ar1, m.se_block, m.sd, m.rho1, m.n);
    EXPECT_NEAR(run.r.mean_wall_force_ratio, 1.0, 0.02) << "servo: time-averaged bed force / (P0 L W)";
    EXPECT_NEAR(m.mean, run.r.mean_wall_force_ratio, 3 * se) << "sampled lid force";
    EXPECT_TRUE(run.r.steady_before_averaging) << "steady from t = " << run.r.steady_from << " s";
    const double H0 = kHeightD * run.c.bed.d;
    EXPECT_GT(run.r.mean_gap, 0.9 * H0) << "gap";
    EXPECT_LT(run.r.mean_gap, 1.2 * H0) << "gap";
  }

  // 2. Velocity profile in the bulk (slabs >= 3 d from both walls). The stabilising force
  //    (m / tau_s)(gammadot z - u_x) pins u_x to gammadot z only up to the lag it needs to carry
  //    the shear-stress gradient; the bed's mass-weighted mean lag is exactly
  //    L = tau_s g stabilising_mean (= tau_s stabilising_fx / M). (a) The bed lags everywhere in
  //    the bulk, gammadot z - u_x >= 0: the shear stress falls towards the lid (sigma_zz does),
  //    so the force must push forward. (b) The walls set u_x, so the lag vanishes there and
  //    peaks mid-bed at about 2 L (twice the mean for a concave profile); if it falls from that
  //    peak to 0 across the fitted slab centres (span 3 d), the slope moves by
  //    2 L / (gammadot span): the tolerance on velocity_slope. With the paper's tau_s = 0.02 s
  //    that is 0.6-1.5 here, i.e. tau_s = 0.02 s does not pin the slope of a 10 d bed (slopes
  //    of 0.9-1.3 were seen over realisations); the next TEST repeats 3000 Pa, 10 1/s with
  //    tau_s = 0.005 s, where it is ~0.25 and excludes the localised control (slope ~0.4).
  //    (c) r^2 >= 0.9, "close to 1": lags within [0, 2 L] leave residuals up to L about the
  //    fitted line, i.e. r^2 >= 1 - 4 L^2 / (5 (gammadot d)^2) = 0.9 for tau_s = 0.005 s; at
  //    tau_s = 0.02 s this is no bound (c is then only the brief's "close to 1").
  for (const ShearRun& run : runs) {
    SCOPED_TRACE(run.tag);
    check_profile_follows_the_stabilising_force(run);
  }

  // 3. sigma_zz in the bulk = P0 + the weight of the bed above (time-averaged z-momentum of the
  //    material above a plane: the lid's mean force is P0 L W and the lid's weight is not
  //    applied; the kinetic part of the stress is included). One 1 d slab averaged over 0.4 s
  //    scatters by 2-3 % (printed), so the check is on the mean over the 16 bulk slabs of the
  //    four runs: within 2 % (the tolerance), with a standard error (sd / sqrt(16))
  //    below 1 % so that 2 % is resolved (measured: mean 1.0037, se 0.0052).
  std::vector<double> all;
  for (const ShearRun& run : runs) {
    SCOPED_TRACE(run.tag);
    const auto ratios = sigma_zz_ratio_in_bulk(run);
    EXPECT_GE(ratios.size(), 4u) << "bulk slabs";
    std::printf("[shear] sigma_zz / (P0 + weight above) %s:", run.tag.c_str());
    for (double q : ratios) std::printf(" %.4f", q);
    std::printf("\n");
    all.insert(all.end(), ratios.begin(), ratios.end());
  }
  {
    double m = 0, s2 = 0;
    for (double q : all) m += q;
    m /= all.size();
    for (double q : all) s2 += (q - m) * (q - m);
    const double sd = std::sqrt(s2 / (all.size() - 1));
    const double se = sd / std::sqrt(static_cast<double>(all.size()));
    std::printf("[shear] sigma_zz / (P0 + weight above), %zu bulk slabs: mean %.4f, sd %.4f, se %.4f\n", all.size(), m,
                sd, se);
    EXPECT_LT(se, 0.01) << "sigma_zz no longer resolved";
    EXPECT_NEAR(m, 1.0, 0.02) << "sigma_zz, mean over the bulk slabs of the four runs";
  }

  // 4. x-momentum of the bed in steady state: the lid pulls it forward (top_wall_fx, the force
  //    on the lid, < 0), the floor holds it back (bottom_wall_fx > 0), and the stabilising
  //    force carries the difference, i.e. the gradient of sigma_xz: -top - bottom + stab = 0
  //    (the bed's momentum change over the window is < 0.1 % of these forces).
  //    Tolerance, 3 standard errors of a conservative error model: each wall's x force
  //    fluctuates like mu times the lid's normal force (sd s P0 L W, s from the 10 ms series),
  //    the walls independently, over only the n = 40 samples of that series (10 ms apart,
  //    nearly uncorrelated): 3 sqrt(2) mu s P0 L W / sqrt(n). That is 10-16 % of |stab| at
  //    600 Pa (it must stay below 20 %); at 3000 Pa, where the stabilising force is a 10 %
  //    difference of the two wall forces, 40-70 %.
  //    With tau_xz = mu sigma_zz and sigma_zz(bottom) - sigma_zz(top) = W / (L W), the total
  //    stabilising force is mu W less the effect of mu growing towards the lid (I grows as
  //    sigma_zz falls): stabilising_mean = stab / W is positive, of order 1/3 at 600 Pa and
  //    below the bulk mu. Relative to the lid's shear force it scales as W / (P0 L W): from
  //    600 to 3000 Pa stab / |top| must shrink (expected ~5x; checked >= 2x).
  for (const ShearRun& run : runs) {
    SCOPED_TRACE(run.tag);
    const auto& R = run.r;
    EXPECT_LT(R.top_wall_fx, 0);
    EXPECT_GT(R.bottom_wall_fx, 0);
    EXPECT_GT(R.stabilising_fx, 0);
    const MeanSE m = mean_se(run.ratio);
    const double load = run.p0 * run.c.bed.length * run.c.bed.width;
    const double tol = 3 * std::sqrt(2.0) * R.bulk_mu * m.sd * load / std::sqrt(static_cast<double>(m.n));
    const double residual = -R.top_wall_fx - R.bottom_wall_fx + R.stabilising_fx;
    std::printf("[shear] x-momentum %s: residual %.5f N = %.2f %% of stab (tolerance %.1f %%)\n", run.tag.c_str(),
                residual, 100 * residual / R.stabilising_fx, 100 * tol / R.stabilising_fx);
    EXPECT_LT(std::fabs(residual), tol) << "x-momentum balance";
    if (run.p0 == 600) {
      EXPECT_LT(tol, 0.2 * R.stabilising_fx) << "the check no longer resolves 20 % of stab";
    }
  }
  for (const ShearRun* run : {&runs[0], &runs[1]}) {
    SCOPED_TRACE(run->tag);
    EXPECT_GT(run->r.stabilising_mean, 0.2) << "stabilising force / bed weight at 600 Pa";
    EXPECT_LT(run->r.stabilising_mean, run->r.bulk_mu) << "stabilising force / bed weight at 600 Pa";
  }
  {
    const double s600 = a600_10.r.stabilising_fx / std::fabs(a600_10.r.top_wall_fx);
    const double s3000 = a3000_10.r.stabilising_fx / std::fabs(a3000_10.r.top_wall_fx);
    std::printf("[shear] stab / |top_fx| at 10 1/s: %.3f (600 Pa), %.3f (3000 Pa)\n", s600, s3000);
    EXPECT_LT(2 * s3000, s600) << "stabilising force relative to the lid's shear force";
  }

  // 5. Rheology of the bulk: dense flow of frictional spheres at I = 0.02-0.08. The GDR MiDi
  //    compilation (Eur. Phys. J. E 14, 341, 2004) and da Cruz et al. (Phys. Rev. E 72, 021309,
  //    2005) give mu(I) rising from mu_s ~ 0.35-0.4 and phi(I) falling from ~0.6 linearly in I
  //    over this range; for 3D spheres with mu_p = 0.5 (Chialvo, Sun & Sundaresan, Phys. Rev. E
  //    85, 021305, 2012) phi_c ~ 0.59. Ranges: phi in [0.55, 0.62], mu in [0.3, 0.55]. Trend:
  //    from the lowest I (3000 Pa, 5 1/s) to the highest (600 Pa, 10 1/s) mu must rise by more
  //    than 3 combined (blocking) standard errors of the per-sample bulk values (expected
  //    ~0.04 from mu(I) of Jop et al., Nature 441, 727, 2006). phi's fall (~0.005-0.012 here) is
  //    not checked: its 1 ms samples are correlated over most of the window (rho_1 = 0.99), so
  //    its error cannot be estimated from one short run.
  for (const ShearRun& run : runs) {
    SCOPED_TRACE(run.tag);
    const auto& R = run.r;
    EXPECT_GT(R.bulk_inertial, 0.01);
    EXPECT_LT(R.bulk_inertial, 0.1);
    EXPECT_GT(R.bulk_phi, 0.55);
    EXPECT_LT(R.bulk_phi, 0.62);
    EXPECT_GT(R.bulk_mu, 0.3);
    EXPECT_LT(R.bulk_mu, 0.55);
  }
  {
    const MeanSE mu_lo = mean_se(a3000_5.r.sample_bulk_mu), mu_hi = mean_se(a600_10.r.sample_bulk_mu);
    std::printf("[shear] I %.3f -> %.3f: mu %.4f +- %.4f -> %.4f +- %.4f (AR(1) %.4f, %.4f; rho1 %.2f); "
                "phi %.4f -> %.4f\n",
                a3000_5.r.bulk_inertial, a600_10.r.bulk_inertial, mu_lo.mean, mu_lo.se_block, mu_hi.mean,
                mu_hi.se_block, mu_lo.se_ar1, mu_hi.se_ar1, mu_hi.rho1, a3000_5.r.bulk_phi, a600_10.r.bulk_phi);
    EXPECT_GT(mu_hi.mean - mu_lo.mean, 3 * std::hypot(mu_hi.se_block, mu_lo.se_block)) << "mu(I) should rise with I";
  }
}

// The stabilising force controls the profile: two runs beside those above.
//  * No stabilising force (600 Pa, 10 1/s). With no x body force the shear stress is uniform in z
//    in steady state, while sigma_zz grows with depth, so mu = tau / sigma_zz falls with depth,
//    below mu_s ~ 0.35-0.4 in the lower bed, which then nearly stops: the shear localises under
//    the lid. Checks: bulk slope < 0.6 (outside every stabilised band above), the lowest bulk
//    slab moves at < 25 % of gammadot z (its lag is far above the 2 L of check (a)), sigma_xz
//    is uniform in the bulk (each slab within 10 % of the bulk mean; one slab scatters by
//    ~3 %), and the walls' x forces balance on their own (within 10 % of |top_wall_fx|). The
//    localised flow creeps towards its final state slowly, so the steady-state detector is
//    not asserted (the momentum change over the window is still < 1 % of the wall force).
//  * tau_s = 0.005 s at 3000 Pa, 10 1/s (the case with the largest slope deviations at 0.02 s):
//    the lag scales with tau_s, so checks (a)-(c) above apply with a slope tolerance
//    2 L / (gammadot span) of ~0.25, which must come out below 0.35 (the control deviates by 0.6).
TEST(ShearCell, StabilisingForceControlsTheProfile) {
  {
    const ShearRun run = shear_run(600, 10, false);
    SCOPED_TRACE(run.tag);
    const auto& R = run.r;
    std::printf("[shear] control: steady from %.3f s (averaging from %.3f s)\n", R.steady_from,
                run.c.settle_time + 0.5 * run.c.shear_time);
    EXPECT_LT(R.velocity_slope, 0.6) << "bulk du/dz / gammadot without the stabilising force";
    EXPECT_DOUBLE_EQ(R.stabilising_fx, 0);
    EXPECT_LT(std::fabs(R.top_wall_fx + R.bottom_wall_fx), 0.1 * std::fabs(R.top_wall_fx)) << "x-momentum balance";
    const auto& P = R.profiles;
    double m = 0;
    int n = 0;
    std::size_t lowest = P.z.size();
    for (std::size_t k = 0; k < P.z.size(); ++k)
      if (in_bulk(run, k)) {
        m += P.sigma_xz[k];
        ++n;
        lowest = std::min(lowest, k);
      }
    ASSERT_GE(n, 4);
    m /= n;
    EXPECT_LT(P.ux[lowest], 0.25 * run.gammadot * P.z[lowest]) << "the lower bulk should nearly stop";
    for (std::size_t k = 0; k < P.z.size(); ++k) {
      if (!in_bulk(run, k)) continue;
      EXPECT_NEAR(P.sigma_xz[k] / m, 1.0, 0.1) << "sigma_xz at z = " << P.z[k] / run.c.bed.d << " d";
    }
  }
  {
    const ShearRun run = shear_run(3000, 10, true, 0.005);
    SCOPED_TRACE(run.tag);
    const double tol = check_profile_follows_the_stabilising_force(run);
    EXPECT_LT(tol, 0.35) << "tau_s = 0.005 s should pin the slope to better than the control's 0.6 deviation";
  }
}

// ---------------------------------------------------------------------------------------------
// 6. Bad shear case files: a CaseError that names the field, and no output file (neither the
//    final name nor NAME.part). The reference is the schema in read_shear_case. A case that is
//    wrongly accepted is run (a few steps), as the command line would, so that it leaves a file.
std::string shear_error_of(const std::string& body, const std::string& tag) {
  const fs::path out = fs::temp_directory_path() / ("segforce_test_shear_bad_" + tag + ".h5");
  fs::remove(out);
  fs::remove(out.string() + ".part");
  const std::string text = "[run]\noutput = \"" + out.string() +
                           "\"\nsettle_time = 0.0002\nshear_time = 0.0002\nprogress = false\n" + body;
  std::string what;
  try {
    CaseReader r = CaseReader::from_string(text, "bad_shear.toml");
    const ShearCase c = segforce::read_shear_case(r);
    segforce::run_shear(c, r);
  } catch (const CaseError& e) {
    what = e.what();
  }
  EXPECT_FALSE(fs::exists(out)) << out;
  EXPECT_FALSE(fs::exists(out.string() + ".part")) << out;
  fs::remove(out);
  fs::remove(out.string() + ".part");
  return what;
}

const std::string kSmallBox = "[bed]\nlength = 4\nwidth = 4\nheight = 8\n";

TEST(ShearCase, WrongTypeNamesField) {
  const std::string e = shear_error_of(kSmallBox + "[shear]\npressure = \"high\"\n", "type");
  EXPECT_NE(e.find("shear.pressure"), std::string::npos) << e;
  EXPECT_NE(e.find("must be a number"), std::string::npos) << e;
}

TEST(ShearCase, UnknownKeyIsRejected) {
  const std::string e = shear_error_of(kSmallBox + "[shear]\npresure = 600\n", "unknown");
  EXPECT_NE(e.find("unknown field shear.presure"), std::string::npos) << e;
  EXPECT_NE(e.find("pressure"), std::string::npos) << "the known fields should be listed: " << e;
}

TEST(ShearCase, NegativeDiameterGivesRange) {
  const std::string e = shear_error_of("[bed]\nd = -0.005\nlength = 4\nwidth = 4\nheight = 8\n", "diameter");
  EXPECT_NE(e.find("bed.d = -0.005 m is out of range: allowed (0, 10] m"), std::string::npos) << e;
}

TEST(ShearCase, ZeroPressureIsRejected) {
  const std::string e = shear_error_of(kSmallBox + "[shear]\npressure = 0\n", "pressure");
  EXPECT_NE(e.find("shear.pressure = 0 Pa is out of range"), std::string::npos) << e;
  EXPECT_NE(e.find("allowed (0, 10000000] Pa"), std::string::npos) << e;
}

TEST(ShearCase, TimeStepAboveStableLimit) {
  const std::string e = shear_error_of(kSmallBox + "[numerics]\ndt_fraction = 0.5\n", "dt");
  EXPECT_NE(e.find("numerics.dt_fraction = 0.5"), std::string::npos) << e;
  EXPECT_NE(e.find("(0, 0.3]"), std::string::npos) << e;
}

TEST(ShearCase, BulkMarginLeavingNoBulk) {
  // height 8 d: a margin of 4 d from each wall leaves nothing; 3.9 d is accepted (not run here).
  const std::string e = shear_error_of(kSmallBox + "[numerics]\nbulk_margin = 4\n", "margin");
  EXPECT_NE(e.find("numerics.bulk_margin"), std::string::npos) << e;
  EXPECT_NE(e.find("height / 2"), std::string::npos) << e;
  CaseReader ok = CaseReader::from_string(kSmallBox + "[numerics]\nbulk_margin = 3.9\n", "ok.toml");
  EXPECT_NO_THROW(segforce::read_shear_case(ok));
}

TEST(ShearCase, ForceSchemeIsOneOfTheEngineSchemes) {
  const std::string e = shear_error_of(kSmallBox + "[numerics]\nforce_scheme = \"pair\"\n", "scheme");
  EXPECT_NE(e.find("numerics.force_scheme"), std::string::npos) << e;
  EXPECT_NE(e.find("automatic, gather, pair-once, sliced"), std::string::npos) << e;
  CaseReader ok = CaseReader::from_string(kSmallBox + "[numerics]\nforce_scheme = \"pair-once\"\n", "ok.toml");
  EXPECT_EQ(segforce::read_shear_case(ok).force_scheme, segforce::ForceScheme::pair_once);
  CaseReader sliced = CaseReader::from_string(kSmallBox + "[numerics]\nforce_scheme = \"sliced\"\n", "sliced.toml");
  EXPECT_EQ(segforce::read_shear_case(sliced).force_scheme, segforce::ForceScheme::sliced);
  EXPECT_THROW(segforce::force_scheme_of("pair"), std::invalid_argument);
}

// The lid check (lid_crossing): a mobile centre above the centre plane of the lid's first layer
// is a lost particle, with the step, the system, both heights and the fields that let it through;
// at or below the plane, nothing (a sphere touching the lid from below has its centre at least a
// radius under it).
TEST(ShearCase, ASphereAboveTheLidIsALostParticle) {
  EXPECT_EQ(segforce::lid_crossing(0.149, 0.15, 10, 0), "");
  EXPECT_EQ(segforce::lid_crossing(0.15, 0.15, 10, 0), "");
  EXPECT_EQ(segforce::lid_crossing(-1e300, 0.15, 10, 0), "");  // a system without mobile spheres
  const std::string m = segforce::lid_crossing(0.1512, 0.15, 4000, 3);
  EXPECT_NE(m.find("lost particle at step 4000 in system 3"), std::string::npos) << m;
  EXPECT_NE(m.find("z = 0.1512 m, above the centre plane of the lid's first layer (0.15 m)"), std::string::npos) << m;
  EXPECT_NE(m.find("bed.wall_hole"), std::string::npos) << m;
  EXPECT_NE(m.find("numerics.overlap_stop"), std::string::npos) << m;
}

// numerics.overlap_stop reaches the engine (engine_config), whose check stops above it
// (EngineInput.OverlapStopIsTheConfiguredLimit); out of (0, 0.5] names the field and range.
TEST(ShearCase, OverlapStopReachesTheEngine) {
  CaseReader def = CaseReader::from_string(kSmallBox, "def.toml");
  EXPECT_DOUBLE_EQ(segforce::engine_config(segforce::read_shear_case(def)).overlap_stop, 0.15);
  CaseReader set = CaseReader::from_string(kSmallBox + "[numerics]\noverlap_stop = 0.08\n", "set.toml");
  EXPECT_DOUBLE_EQ(segforce::engine_config(segforce::read_shear_case(set)).overlap_stop, 0.08);
  const std::string e = shear_error_of(kSmallBox + "[numerics]\noverlap_stop = 0.6\n", "stop");
  EXPECT_NE(e.find("numerics.overlap_stop"), std::string::npos) << e;
  EXPECT_NE(e.find("(0, 0.5]"), std::string::npos) << e;
}

}  // namespace
