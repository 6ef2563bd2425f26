// The progress line's numbers (host/run/progress.hpp), on a clock the test sets. Reference: the
// definitions: steps/s = the running engine's steps since begin_engine over the wall time since,
// particle-steps/s = that times the engine's spheres, fraction = (offset + t_sim) / t_end, ETA =
// the wall time so far times (1 - fraction) / fraction. A campaign batch runs its phase-A groups
// and then phase B on engines of different sizes (phase B's shrinking at each repack), and a
// restored engine starts at its checkpoint's step: the rates must be the running engine's, not
// its steps over the whole run's wall time and the batch's spheres.
#include "host/run/progress.hpp"

#include <gtest/gtest.h>

#include <fcntl.h>
#include <poll.h>
#include <unistd.h>

#include <cstdio>
#include <cstdlib>
#include <string>
#include <utility>
#include <vector>

namespace {

using namespace segforce;

TEST(Progress, OneEngineRatesFractionAndEta) {
  double now = 100.0;
  Progress p(1.0, 200, false, [&] { return now; });
  now += 10.0;
  const ProgressReading r = p.reading(0.25, 1000);
  EXPECT_DOUBLE_EQ(r.t_sim, 0.25);
  EXPECT_DOUBLE_EQ(r.fraction, 0.25);
  EXPECT_DOUBLE_EQ(r.steps_per_s, 100.0);
  EXPECT_DOUBLE_EQ(r.particle_steps_per_s, 2.0e4);
  EXPECT_DOUBLE_EQ(r.eta_s, 30.0);
  EXPECT_DOUBLE_EQ(p.elapsed_s(), 10.0);
}

TEST(Progress, EachEngineCountsItsOwnStepsAndSpheres) {
  double now = 0.0;
  Progress p(3.0, 999, false, [&] { return now; });  // 999: the batch's spheres, not any engine's
  p.begin_engine(100, 0);                             // phase-A group 1: 100 spheres
  now = 10.0;
  ProgressReading r = p.reading(1.0, 1000);
  EXPECT_DOUBLE_EQ(r.steps_per_s, 100.0);
  EXPECT_DOUBLE_EQ(r.particle_steps_per_s, 1.0e4);
  p.set_offset(1.0);       // the next engine's clock starts at 1 s of the line's
  p.begin_engine(50, 0);   // 50 spheres, its steps from 0
  now = 14.0;
  r = p.reading(0.5, 200);
  EXPECT_DOUBLE_EQ(r.t_sim, 1.5);
  EXPECT_DOUBLE_EQ(r.fraction, 0.5);
  EXPECT_DOUBLE_EQ(r.steps_per_s, 50.0);            // 200 steps in its 4 s, not in 14 s
  EXPECT_DOUBLE_EQ(r.particle_steps_per_s, 2500.0); // over its 50 spheres
  EXPECT_DOUBLE_EQ(r.eta_s, 14.0);                  // the whole run's wall time: half done in 14 s
  p.begin_engine(20, 200);  // repacked at step 200 without the finished members: 20 spheres left
  now = 16.0;
  r = p.reading(0.75, 300);
  EXPECT_DOUBLE_EQ(r.t_sim, 1.75);                  // the offset stays
  EXPECT_DOUBLE_EQ(r.steps_per_s, 50.0);            // 100 steps since the repack, in 2 s
  EXPECT_DOUBLE_EQ(r.particle_steps_per_s, 1000.0);
}

TEST(Progress, ARestoredEngineCountsFromItsCheckpointsStep) {
  double now = 0.0;
  Progress p(1.0, 10, false, [&] { return now; });
  p.begin_engine(10, 5000);  // restored at step 5000
  now = 2.0;
  EXPECT_DOUBLE_EQ(p.reading(0.5, 5100).steps_per_s, 50.0);  // 100 steps in 2 s, not 5100
}

TEST(Progress, NoWallTimeYetGivesZeroRatesNotInfinity) {
  double now = 5.0;
  Progress p(2.0, 10, false, [&] { return now; });
  const ProgressReading r = p.reading(0.0, 0);
  EXPECT_EQ(r.steps_per_s, 0.0);
  EXPECT_EQ(r.particle_steps_per_s, 0.0);
  EXPECT_EQ(r.eta_s, 0.0);
  p.set_offset(1.0);
  p.begin_engine(10, 0);
  const ProgressReading q = p.reading(0.0, 7);  // steps but no time on this engine yet
  EXPECT_EQ(q.steps_per_s, 0.0);
  EXPECT_DOUBLE_EQ(q.fraction, 0.5);
}

// stderr sent to another file descriptor until restore() or the end of the scope.
class StderrRedirect {
 public:
  StderrRedirect(const StderrRedirect&) = delete;
  StderrRedirect& operator=(const StderrRedirect&) = delete;
  bool ok() const { return saved_ >= 0; }
  void restore() {
    if (saved_ < 0) return;
    std::fflush(stderr);
    dup2(saved_, STDERR_FILENO);
    close(saved_);
    saved_ = -1;
  }

 protected:
  StderrRedirect() = default;
  ~StderrRedirect() { restore(); }
  void redirect_to(int fd) {
    std::fflush(stderr);
    saved_ = dup(STDERR_FILENO);
    if (saved_ >= 0 && dup2(fd, STDERR_FILENO) < 0) {  // not redirected: ok() says so
      close(saved_);
      saved_ = -1;
    }
  }

 private:
  int saved_ = -1;
};

// stderr on the slave side of a pseudo-terminal for the test's scope, so that isatty() is true
// as on a user's terminal; text() is what reached the terminal.
class TerminalStderr : public StderrRedirect {
 public:
  TerminalStderr() {
    master_ = posix_openpt(O_RDWR | O_NOCTTY);
    if (master_ < 0 || grantpt(master_) != 0 || unlockpt(master_) != 0) return;
    slave_ = open(ptsname(master_), O_RDWR | O_NOCTTY);
    if (slave_ >= 0) redirect_to(slave_);
  }
  ~TerminalStderr() {
    restore();
    if (slave_ >= 0) close(slave_);
    if (master_ >= 0) close(master_);
  }
  std::string text() {
    restore();
    std::string out;
    char buf[4096];
    pollfd pfd{master_, POLLIN, 0};
    while (poll(&pfd, 1, 100) > 0 && (pfd.revents & POLLIN)) {
      const ssize_t k = read(master_, buf, sizeof buf);
      if (k <= 0) break;
      out.append(buf, static_cast<std::size_t>(k));
    }
    return out;
  }

 private:
  int master_ = -1, slave_ = -1;
};

std::size_t count(const std::string& s, const std::string& what) {
  std::size_t n = 0;
  for (std::size_t at = s.find(what); at != std::string::npos; at = s.find(what, at + 1)) ++n;
  return n;
}

// Reference: update()'s documented behaviour (host/run/progress.hpp, progress.cpp): on a terminal
// the line is rewritten in place (a carriage return first) at most every 0.5 s of the clock, with
// reading()'s numbers; finish() ends it with a newline. Here 1000 spheres, 100 steps in the first
// second, a quarter of the run: 100 steps/s, 1e5 particle-steps/s, ETA 3 s.
TEST(Progress, PrintsTheLineOnATerminalAtMostEveryHalfSecond) {
  TerminalStderr term;
  if (!term.ok()) GTEST_SKIP() << "no pseudo-terminal on this machine";
  double now = 100.0;
  Progress p(1.0, 1000, true, [&] { return now; });
  now = 100.2;
  p.update(0.05, 20);  // 0.2 s after the start: too soon
  now = 101.0;
  p.update(0.25, 100);
  now = 101.3;
  p.update(0.3, 130);  // 0.3 s after the last line: too soon
  p.finish();
  const std::string out = term.text();
  EXPECT_EQ(count(out, "t = "), 1u) << out;
  EXPECT_NE(out.find("\r  t = 0.2500 / 1.0000 s   25.0%       100 steps/s  1e+05 particle-steps/s  ETA      3 s"),
            std::string::npos)
      << out;
  ASSERT_FALSE(out.empty());
  EXPECT_EQ(out.back(), '\n') << "finish() ends the line";
}

// Reference: the same; a progress line asked not to print (enabled = false: -q) prints nothing,
// even on a terminal, and finish() adds no newline to a line never printed.
TEST(Progress, DisabledPrintsNothingOnATerminal) {
  TerminalStderr term;
  if (!term.ok()) GTEST_SKIP() << "no pseudo-terminal on this machine";
  double now = 0.0;
  Progress p(1.0, 1000, false, [&] { return now; });
  now = 2.0;
  p.update(0.5, 100);
  p.finish();
  EXPECT_EQ(term.text(), "");
}

// stderr into a temporary file for the test's scope (not a terminal: a log, a Slurm job's output);
// text() is what was written to it.
class FileStderr : public StderrRedirect {
 public:
  FileStderr() : file_(std::tmpfile()) {
    if (file_) redirect_to(fileno(file_));
  }
  ~FileStderr() {
    restore();
    if (file_) std::fclose(file_);
  }
  std::string text() {
    restore();
    std::string out;
    std::rewind(file_);
    char buf[4096];
    for (std::size_t k; (k = std::fread(buf, 1, sizeof buf, file_)) > 0;) out.append(buf, k);
    return out;
  }

 private:
  std::FILE* file_ = nullptr;
};

// Reference: update()'s documented behaviour when stderr is not a terminal: a line of its own
// (ending in a newline, no carriage return) at most every log_interval_s of the clock, with
// reading()'s numbers and the wall time so far. Here 1000 spheres over 10 s of simulated time:
// at 60 s of wall, 1000 steps and a quarter done: 1000/60 = 16.7 steps/s, 1.67e4 particle-steps/s,
// ETA 60 x 0.75 / 0.25 = 180 s; at 120 s, 2000 steps and half done: ETA 120 s.
TEST(Progress, ALogGetsALineOfItsOwnEveryInterval) {
  FileStderr log;
  ASSERT_TRUE(log.ok());
  double now = 0.0;
  Progress p(10.0, 1000, true, [&] { return now; }, 60);
  now = 30;
  p.update(1.0, 100);  // too soon
  now = 60;
  p.update(2.5, 1000);
  now = 100;
  p.update(3.0, 1200);  // 40 s after the last line: too soon
  now = 120;
  p.update(5.0, 2000);
  p.finish();
  const std::string out = log.text();
  EXPECT_EQ(count(out, "progress: "), 2u) << out;
  EXPECT_EQ(count(out, "\n"), 2u) << out;
  EXPECT_EQ(out.find('\r'), std::string::npos) << "no carriage return in a log";
  EXPECT_NE(out.find("  progress: t = 2.5000 / 10.0000 s   25.0%  17 steps/s  1.67e+04 particle-steps/s  60 s so far, "
                     "ETA 180 s\n"),
            std::string::npos)
      << out;
  EXPECT_NE(out.find("t = 5.0000 / 10.0000 s   50.0%  17 steps/s  1.67e+04 particle-steps/s  120 s so far, ETA 120 s\n"),
            std::string::npos)
      << out;
}

// Reference: the same; -q (enabled = false) and an interval of 0 print nothing to a log.
TEST(Progress, ALogGetsNothingWhenQuietOrWithoutAnInterval) {
  for (const auto& [enabled, interval] : {std::pair{false, 60.0}, std::pair{true, 0.0}}) {
    FileStderr log;
    ASSERT_TRUE(log.ok());
    double now = 0.0;
    Progress p(1.0, 1000, enabled, [&] { return now; }, interval);
    for (int k = 1; k <= 5; ++k) {
      now = 100.0 * k;
      p.update(0.1 * k, 100 * k);
    }
    p.finish();
    EXPECT_EQ(log.text(), "") << "enabled " << enabled << ", interval " << interval;
  }
}

// Reference: warn()'s documented behaviour: in a log it is one line, with no blank line before;
// on a terminal it ends a line being rewritten in place (a newline after it) before its own line.
TEST(Progress, AWarningIsOneLineInALog) {
  FileStderr log;
  ASSERT_TRUE(log.ok());
  Progress p(1.0, 1000, false);
  p.warn("something");
  p.finish();
  EXPECT_EQ(log.text(), "warning: something\n");
}

TEST(Progress, AWarningEndsTheLineOnATerminal) {
  TerminalStderr term;
  if (!term.ok()) GTEST_SKIP() << "no pseudo-terminal on this machine";
  double now = 0.0;
  Progress p(1.0, 1000, true, [&] { return now; });
  now = 1.0;
  p.update(0.5, 100);
  p.warn("something");
  p.finish();  // nothing left to end
  const std::string out = term.text();
  EXPECT_NE(out.find("ETA      1 s   \r\nwarning: something\r\n"), std::string::npos) << out;
  EXPECT_EQ(count(out, "\n"), 2u) << out;
}

// Reference: overlap_warning's rule (host/run/progress.hpp): warn above warn_above, then only
// above 1.25 times the last overlap warned of. A series hovering at 2-3 % warns at 2 % and 2.6 %
// (above 2.5 %), not at 2.4 % or 3.2 % (below 3.25 %); 4 % warns again.
TEST(Progress, OverlapWarningsOnlyForNewRecordsBeyondAQuarter) {
  double warned = 0;
  std::vector<double> at;
  for (double o : {0.005, 0.02, 0.024, 0.019, 0.026, 0.032, 0.03, 0.04})
    if (!overlap_warning(o, 0.01, 0.15, warned).empty()) at.push_back(o);
  EXPECT_EQ(at, (std::vector<double>{0.02, 0.026, 0.04}));
  EXPECT_DOUBLE_EQ(warned, 0.04);
  double w = 0;
  const std::string m = overlap_warning(0.0372, 0.01, 0.15, w);
  EXPECT_EQ(m, "max overlap 3.72 % of a radius, the largest so far (warned above 1 %, again above 4.65 %; the run "
               "stops above 15 %, numerics.overlap_stop)");
}

}  // namespace
