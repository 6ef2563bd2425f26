#include "host/run/run_files.hpp"

#include "host/io/run_info.hpp"
#include "host/run/stop.hpp"

#include <cerrno>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <sstream>
#include <cstring>

namespace segforce {

namespace {

std::string stem_of(const std::string& output) {
  std::string stem = output;
  if (stem.size() > 3 && stem.compare(stem.size() - 3, 3, ".h5") == 0) stem.resize(stem.size() - 3);
  return stem;
}

// Case fields that may differ between a checkpoint and the case it is continued with (or be absent
// from a checkpoint written before they existed): where the files go and when they are written,
// and the run settings (is_run_setting), not what is computed.
bool may_differ(const std::string& field) { return field.rfind("output.", 0) == 0 || is_run_setting(field); }

// "run.output, run.name, ...": the run settings, for messages.
std::string run_settings_list() {
  std::string s;
  for (const char* f : kRunSettingFields) s += (s.empty() ? "" : ", ") + std::string(f);
  return s;
}

std::string fmt(double x) {
  std::ostringstream s;
  s.precision(6);
  s << x;
  return s.str();
}

// A folder must take a new file: creating and removing a probe says so before the run starts.
void check_writable(const std::string& path) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const fs::path dir = fs::path(path).parent_path();
  if (!dir.empty()) fs::create_directories(dir, ec);
  if (ec) throw IoError("cannot create the folder " + dir.string() + " for " + path + ": " + ec.message());
  const std::string probe = path + ".part";
  errno = 0;
  std::FILE* f = std::fopen(probe.c_str(), "wb");
  if (!f)
    throw IoError("cannot write " + probe + (errno ? std::string(": ") + std::strerror(errno) : std::string()) +
                  " (is the folder writable?)");
  std::fclose(f);
  std::remove(probe.c_str());
}

}  // namespace

OutputOptions read_output_options(CaseReader& r) {
  OutputOptions o;
  o.snapshot_interval = r.number("output", "snapshot_interval", 0, "s", Range::closed(0, 1e6));
  o.contacts = r.boolean("output", "contacts", false);
  o.checkpoint_interval = r.number("output", "checkpoint_interval", 0, "s", Range::closed(0, 1e6));
  o.checkpoint_wall = r.number("output", "checkpoint_wall_interval", 1800, "s", Range::closed(0, 1e7));
  o.keep_checkpoint = r.boolean("output", "keep_checkpoint", false);
  o.checkpoint = r.string("output", "checkpoint", "");
  o.snapshot_dir = r.string("output", "snapshot_dir", "");
  if (o.contacts && o.snapshot_interval == 0)
    r.fail("output.contacts", "= true needs snapshots: set output.snapshot_interval > 0");
  return o;
}

std::string default_checkpoint_path(const std::string& output) { return stem_of(output) + ".checkpoint.h5"; }
std::string default_snapshot_dir(const std::string& output) { return stem_of(output) + "_snapshots"; }

RunFiles::RunFiles(const std::string& job, const std::string& output, const OutputOptions& options,
                   const CaseReader& resolved, double dt)
    : job_(job), output_(output), opt_(options), case_fields_(resolved.resolved()),
      start_(std::chrono::steady_clock::now()), last_checkpoint_(start_) {
  checkpoint_ = opt_.checkpoint.empty() ? default_checkpoint_path(output) : opt_.checkpoint;
  auto steps = [&](double interval) { return interval > 0 ? std::max(1L, std::lround(interval / dt)) : 0L; };
  snap_every_ = steps(opt_.snapshot_interval);
  ckpt_every_ = steps(opt_.checkpoint_interval);
  stop_step_ = opt_.stop_at >= 0 ? std::lround(opt_.stop_at / dt) : -1;

  if (!opt_.restart.empty()) {
    Checkpoint c = read_checkpoint(opt_.restart);
    if (c.job != job)
      throw CaseError(opt_.restart + " is a checkpoint of a " + c.job + " run; this case is a " + job + " run");
    for (const auto& [field, value] : case_fields_) {
      if (may_differ(field)) continue;
      auto it = c.case_fields.find(field);
      if (it == c.case_fields.end() || it->second != value)
        throw CaseError("checkpoint " + opt_.restart + " belongs to another case: field " + field + " is " +
                        (it == c.case_fields.end() ? std::string("absent") : "\"" + it->second + "\"") +
                        " there and \"" + value + "\" here (only [output] and " + run_settings_list() +
                        " may change on a restart)");
    }
    for (const auto& [field, value] : c.case_fields)
      if (!may_differ(field) && !case_fields_.count(field))
        throw CaseError("checkpoint " + opt_.restart + " belongs to another case: field " + field + " = \"" + value +
                        "\" there is absent here");
    if (c.backend != ExecSpace::name())
      std::fprintf(stderr, "warning: %s was written on the %s backend, this run uses %s: the continued run is "
                           "correct but not bitwise the one that was interrupted\n",
                   opt_.restart.c_str(), c.backend.c_str(), ExecSpace::name());
    StateReader read(c.driver);
    read("files.wall_s", wall_before_);
    read("files.restarts", restarts_);
    ++restarts_;
    restarted_ = true;
    last_good_time_ = opt_.restart == checkpoint_ ? c.time : -1;
    restart_ = std::move(c);
  }
  if (snap_every_ > 0) {
    const std::string dir = opt_.snapshot_dir.empty() ? default_snapshot_dir(output) : opt_.snapshot_dir;
    snapshots_ = std::make_unique<SnapshotWriter>(dir, std::filesystem::path(stem_of(output)).filename().string(),
                                                  opt_.contacts);
    if (restart_) snapshots_->load(restart_->driver);
    check_writable(snapshots_->xdmf_path());
  }
  check_writable(checkpoint_);

  result_ = std::make_unique<H5Output>(output);
  write_run_info(*result_, "segforce-result", job);
  for (const auto& [k, v] : case_fields_) result_->attr("/case", k, v);
  result_->attr("/", "checkpoint", checkpoint_);
  result_->attr("/", "restarts", static_cast<double>(restarts_));
  if (restarted_) result_->attr("/", "restarted_from", opt_.restart);
  result_->flush();
}

void RunFiles::start(const Engine& e, long step, double time) {
  if (!snapshots_ || restarted_) return;
  try {
    snapshots_->write(e, step, time);
  } catch (const IoError& err) {
    output_failed(err);
  }
}

void RunFiles::output_failed(const IoError& err) {
  const std::string msg = std::string(err.what()) + "; the run stops; " +
                          (last_good_time_ >= 0 ? "the last good checkpoint " + checkpoint_ + " (t = " +
                                                      fmt(last_good_time_) + " s) is kept"
                                                : std::string("no checkpoint was written yet"));
  try {  // best effort: the disk that failed may refuse this too
    result_->attr("/", "status", "failed");
    result_->attr("/", "error", msg);
    result_->flush();
  } catch (...) {
  }
  throw IoError(msg);
}

double RunFiles::wall_s() const {
  return wall_before_ + std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
}

void RunFiles::after_step(const Engine& e, long step, double time, const std::function<void(DriverState&)>& save) {
  if (snap_every_ > 0 && step % snap_every_ == 0) {
    try {
      snapshots_->write(e, step, time);
    } catch (const IoError& err) {
      output_failed(err);
    }
  }
  const bool stop = stop_requested() || (stop_step_ >= 0 && step >= stop_step_);
  bool due = stop || (ckpt_every_ > 0 && step % ckpt_every_ == 0);
  if (!due && opt_.checkpoint_wall > 0)
    due = std::chrono::duration<double>(std::chrono::steady_clock::now() - last_checkpoint_).count() >=
          opt_.checkpoint_wall;
  if (!due) return;
  write_checkpoint_now(e, step, time, save);
  if (!stop) return;
  const int sig = stop_signal();
  const std::string why = sig == SIGINT ? "SIGINT" : sig == SIGTERM ? "SIGTERM" : sig ? "signal " + std::to_string(sig)
                                                                                      : "stop request";
  const bool timed = sig == 0 && stop_step_ >= 0 && step >= stop_step_;
  result_->attr("/", "status", "interrupted");
  result_->attr("/", "interrupted_by", timed ? "--stop-at" : why);
  result_->attr("/", "interrupted_at", time, "s");
  result_->attr("/", "wall_time", wall_s(), "s");
  result_->flush();
  throw RunInterrupted((timed ? "stopped at the --stop-at time" : "stopped by " + why) + ", t = " + fmt(time) +
                           " s (step " + std::to_string(step) + "); checkpoint written to " + checkpoint_,
      checkpoint_, time);
}

void RunFiles::write_checkpoint_now(const Engine& e, long step, double time,
                                    const std::function<void(DriverState&)>& save) {
  Checkpoint c;
  c.job = job_;
  c.step = step;
  c.time = time;
  c.case_fields = case_fields_;
  c.engine = e.save();
  save(c.driver);
  if (snapshots_) snapshots_->save(c.driver);
  StateWriter w(c.driver);
  w("files.wall_s", wall_s());
  w("files.restarts", restarts_);
  try {
    write_checkpoint(checkpoint_, c);
  } catch (const IoError& err) {
    output_failed(err);
  }
  last_good_time_ = time;
  last_checkpoint_ = std::chrono::steady_clock::now();
}

void RunFiles::finish(const Engine& e, long step, double time, const std::function<void(DriverState&)>& save) {
  if (opt_.keep_checkpoint) write_checkpoint_now(e, step, time, save);
  try {
    result_->attr("/", "wall_time", wall_s(), "s");
    result_->attr("/", "finished", utc_now());
    result_->attr("/", "status", "finished");
    result_->commit();
  } catch (const IoError& err) {
    output_failed(err);
  }
  if (!opt_.keep_checkpoint) {
    std::remove(checkpoint_.c_str());
    std::remove((checkpoint_ + ".part").c_str());
  }
}

}  // namespace segforce
