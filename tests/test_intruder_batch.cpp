// Phase B of a campaign batch (host/run/intruder.cpp measure_intruders) does no per-member device
// work in its step loop: the kernel launches, View allocations and deep copies of the loop are
// the same for a batch of 2 and of 8 members. On a GPU each of them costs ~10-100 us whatever
// its size, so anything per member costs S times that per step (with S = 164 members, more than
// the step itself); on the CPU they are counted (bench/kokkos_counts.hpp), which a CPU run can
// check in seconds although it does not feel their cost. (A host backend does not see the mirror
// allocations and mirror copies a GPU would make, but per-member work also launches kernels or
// allocates device Views, which it does see.)
//
// Why the difference must be exactly 0: the members are copies of one tiny member on one bed,
// so every system of both batches has the same trajectory (the engine's systems are independent),
// the neighbour rebuilds (the largest displacement over the systems) fall on the same steps, all
// members take their samples, shell counts and profiles on the same steps and stop together.
// Counts that depend on the batch can then only come from work done per member or per system.
//
// Cost: one phase A of the tiny bed and 2 x 1688 steps of 2 and 8 members, ~4 s at 1 thread.
#include "bench/kokkos_counts.hpp"
#include "host/case/reader.hpp"
#include "host/run/intruder.hpp"
#include "host/run/progress.hpp"

#include <gtest/gtest.h>

#include <cstdio>
#include <string>
#include <vector>

namespace {

using namespace segforce;

struct LoopCounts {
  KokkosCounts counts;  // from the first after_step to the last
  long steps = 0;
  std::size_t shell_samples = 0;  // contact-ratio samples of member 0 (the shell counts ran)
  std::vector<double> z0_series;  // member 0's height series
};

LoopCounts count_phase_b(const IntruderCase& c, const ShearedBed& bed, std::size_t S) {
  const std::vector<const IntruderCase*> cases(S, &c);
  const std::vector<const ShearedBed*> beds(S, &bed);
  Progress progress(c.measure_time, 0, false);
  LoopCounts out;
  KokkosCounter counter;
  KokkosCounts first;
  long first_step = -1;
  PhaseHooks hooks;
  hooks.after_step = [&](const Engine&, long step, double, const PhaseHooks::Save&) {
    if (first_step < 0) {
      first = counter.counts();
      first_step = step;
    }
    out.counts = counter.counts() - first;
    out.steps = step - first_step;
  };
  const IntruderDone done = [&](std::size_t k, const IntruderResult& r, const IntruderSeries& s) {
    EXPECT_TRUE(r.error.empty()) << r.error;
    if (k != 0) return;
    out.shell_samples = s.contact_ratio.size();
    out.z0_series = s.z;
  };
  measure_intruders(cases, beds, progress, done, hooks);
  return out;
}

TEST(IntruderBatch, PhaseBStepLaunchesAllocationsAndCopiesDoNotGrowWithTheBatch) {
  // The campaign tests' tiny cell (6 x 6 x 8 d, ~310 spheres, R = 2): 0.03 s of measurement with
  // a sample every 1 ms gives 30 samples, so shell counts and profiles (every 10th sample) run 3 times.
  CaseReader reader = CaseReader::from_string(
      "[run]\nsettle_time = 0.1\nshear_time = 0.1\nprogress = false\n"
      "[bed]\nlength = 6\nwidth = 6\nheight = 8\nseed = 1\n"
      "[intruder]\nsettle_in_time = 0\nmeasure_time = 0.03\nmin_time = 0\ntarget_rel_error = 0\n",
      "batch_launches");
  const IntruderCase c = read_intruder_case(reader);
  Progress progress_a(1, 0, false);
  const std::vector<ShearedBed> bed = shear_beds({c.shear}, progress_a);
  ASSERT_TRUE(bed[0].error.empty()) << bed[0].error;

  const LoopCounts two = count_phase_b(c, bed[0], 2);
  const LoopCounts eight = count_phase_b(c, bed[0], 8);
  ASSERT_GT(two.steps, 0);
  ASSERT_EQ(two.steps, eight.steps);
  ASSERT_GE(two.shell_samples, 2u);  // the every-10th-sample branch ran
  EXPECT_EQ(two.shell_samples, eight.shell_samples);
  EXPECT_EQ(two.z0_series, eight.z0_series);  // member 0's trajectory, bit for bit
  const double n = static_cast<double>(two.steps);
  std::printf("[batch] %ld steps; per step, S = 2: %.3f launches, %.3f allocations, %.3f deep copies; "
              "S = 8: %.3f, %.3f, %.3f\n",
              two.steps, two.counts.launches / n, two.counts.allocations / n, two.counts.deep_copies / n,
              eight.counts.launches / n, eight.counts.allocations / n, eight.counts.deep_copies / n);
  EXPECT_GT(two.counts.launches, 0);
  EXPECT_EQ(eight.counts.launches, two.counts.launches);
  EXPECT_EQ(eight.counts.allocations, two.counts.allocations);
  EXPECT_EQ(eight.counts.deep_copies, two.counts.deep_copies);
}

}  // namespace
