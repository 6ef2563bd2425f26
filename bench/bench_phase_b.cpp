// segforce_bench_phase_b: phase B of a campaign batch (host/run/intruder.cpp measure_intruders)
// for S copies of one tiny tethered member, S from a list, so that the per-step overhead that
// grows with the number of systems shows as a falling throughput and as counts.
//
// One bed is loaded and sheared once (phase A, untimed); then, for each S, S members on that bed
// go into one engine (the campaign runner's phase B, S systems) and measure for --measure s with
// no early stop. Two passes per S: one timed (wall clock over measure_intruders, particle-steps
// per second), one counted (Kokkos Tools callbacks, bench/kokkos_counts.hpp: kernel launches,
// View allocations and deep copies per step of the step loop, set-up excluded). On a GPU each of
// those is ~10-100 us whatever its size, so counts that grow with S cost S x that per step there
// even where the CPU time does not show it.
#include "bench/kokkos_counts.hpp"
#include "host/case/reader.hpp"
#include "host/run/intruder.hpp"
#include "host/run/kokkos_init.hpp"
#include "host/run/progress.hpp"

#include <CLI/CLI.hpp>
#include <Kokkos_Core.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

namespace {

using namespace segforce;

struct PassResult {
  double wall_s = 0;
  long steps = 0;
  long particles = 0;
  long rebuilds = 0;      // neighbour rebuilds in the step loop (any system's displacement triggers one for all)
  KokkosCounts per_loop;  // the step loop's counts (the first after_step to the last)
  KokkosCounts worst;     // the most of each in one step (a sample step with shell counts)
};

// Phase B of S members, timed or counted.
PassResult phase_b(const IntruderCase& c, const ShearedBed& bed, std::size_t S, bool counted) {
  const std::vector<const IntruderCase*> cases(S, &c);
  const std::vector<const ShearedBed*> beds(S, &bed);
  Progress progress(c.measure_time, 0, false);
  PassResult r;
  KokkosCounts first, last, previous;
  std::unique_ptr<KokkosCounter> counter;
  if (counted) counter = std::make_unique<KokkosCounter>();
  PhaseHooks hooks;
  long n_first = -1, rebuilds_first = 0;
  hooks.after_step = [&](const Engine& e, long step, double, const PhaseHooks::Save&) {
    if (counter) {
      const KokkosCounts now = counter->counts();
      if (n_first >= 0) {
        const KokkosCounts d = now - previous;
        r.worst = {std::max(r.worst.launches, d.launches), std::max(r.worst.allocations, d.allocations),
                   std::max(r.worst.deep_copies, d.deep_copies)};
      }
      (n_first < 0 ? first : last) = now;
      previous = now;
    }
    if (n_first < 0) {
      n_first = step;
      rebuilds_first = e.rebuild_count();
    }
    r.steps = step - n_first;
    r.rebuilds = e.rebuild_count() - rebuilds_first;
    r.particles = e.state().size();
  };
  const auto t0 = std::chrono::steady_clock::now();
  measure_intruders(cases, beds, progress, {}, hooks);
  r.wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  r.per_loop = last - first;
  return r;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"segforce_bench_phase_b: phase B throughput and per-step launches against the batch size"};
  std::vector<std::size_t> members = {1, 16};
  double measure = 0.2;
  bool small = false;
  int threads = 0;
  app.add_option("--members", members, "batch sizes S to run, in order (the first is the reference)")->delimiter(',');
  app.add_option("--measure", measure, "s of measurement per run (the tiny member: ~380 spheres)");
  app.add_flag("--small", small, "ctest size: S = 1,4 and 0.02 s");
  std::vector<double> cell = {6, 6, 8};
  double skin = 0.1, size_ratio = 2, settle = 0.1, shear = 0.1;
  app.add_option("--cell", cell, "bed length, width, height in d (the paper cell: 30,10,30)")
      ->delimiter(',')
      ->expected(3);
  app.add_option("--skin", skin, "numerics.skin, d (the trajectory does not depend on it, the speed does)");
  app.add_option("--R", size_ratio, "intruder size ratio");
  app.add_option("--settle", settle, "phase A loading, s (a tall cell needs ~1 s for its lid to land)");
  app.add_option("--shear", shear, "phase A shear, s");
  app.add_option("--threads", threads, "Kokkos host threads (default: OMP_NUM_THREADS)");
  std::string scheme = "automatic";
  app.add_option("--scheme", scheme, "numerics.force_scheme")
      ->check(CLI::IsMember({"automatic", "gather", "pair-once", "sliced", "scatter"}))
      ->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  if (small) {
    members = {1, 4};
    measure = 0.02;
  }
  Kokkos::ScopeGuard kokkos(kokkos_settings(threads));

  // By default the smallest cell the box rule allows for R = 2 (6 x 6 d, 8 d high), as the
  // campaign tests.
  std::ostringstream text;
  text << "[run]\nsettle_time = " << settle << "\nshear_time = " << shear << "\nprogress = false\n"
       << "[bed]\nlength = " << cell[0] << "\nwidth = " << cell[1] << "\nheight = " << cell[2] << "\nseed = 1\n"
       << "[numerics]\nskin = " << skin << "\nforce_scheme = \"" << scheme << "\"\n"
       << "[intruder]\nsize_ratio = " << size_ratio << "\nsettle_in_time = 0\nmeasure_time = " << measure
       << "\nmin_time = 0\ntarget_rel_error = 0\n";
  CaseReader reader = CaseReader::from_string(text.str(), "bench_phase_b");
  const IntruderCase c = read_intruder_case(reader);
  Progress progress_a(c.shear.settle_time + c.shear.shear_time, 0, false);
  const std::vector<ShearedBed> bed = shear_beds({c.shear}, progress_a);
  if (!bed[0].error.empty()) {
    std::fprintf(stderr, "phase A failed: %s\n", bed[0].error.c_str());
    return 1;
  }
  std::printf("segforce_bench_phase_b: %s, concurrency %d, dt %.3g s, %.3g s measured, cell %g x %g x %g d, "
              "skin %g d, R %g, %zu spheres per member, force scheme %s\n",
              Kokkos::DefaultExecutionSpace::name(), Kokkos::DefaultExecutionSpace().concurrency(), c.shear.dt,
              measure, cell[0], cell[1], cell[2], skin, size_ratio, bed[0].state.size() + 1, scheme.c_str());
  std::printf("%4s %9s %6s %10s %14s %11s %11s %11s %17s %9s\n", "S", "particles", "steps", "wall_s", "part-steps/s",
              "launch/step", "alloc/step", "copy/step", "worst step l/a/c", "rebuilds");
  double rate0 = 0;
  for (std::size_t S : members) {
    const PassResult t = phase_b(c, bed[0], S, false);
    const PassResult n = phase_b(c, bed[0], S, true);
    const double rate = t.wall_s > 0 ? double(t.particles) * t.steps / t.wall_s : 0;
    if (rate0 == 0) rate0 = rate;
    const double steps = n.steps > 0 ? double(n.steps) : 1;
    std::printf("%4zu %9ld %6ld %10.3f %14.4g %11.3f %11.3f %11.3f %7ld/%3ld/%3ld %9ld   rate / first %.3f\n", S,
                t.particles, t.steps, t.wall_s, rate, n.per_loop.launches / steps, n.per_loop.allocations / steps,
                n.per_loop.deep_copies / steps, n.worst.launches, n.worst.allocations, n.worst.deep_copies,
                n.rebuilds, rate / rate0);
  }
  return 0;
}
