#pragma once
// The files of one run and when they are written: the result file (OUTPUT.part until the run
// finishes), particle snapshots with their XDMF index, and checkpoints, at the intervals of the
// case's [output] table, on SIGINT / SIGTERM and at --stop-at. docs/output-format.md describes
// the files; docs/case-format.md the [output] fields.
#include "host/case/reader.hpp"
#include "host/io/checkpoint.hpp"
#include "host/io/h5.hpp"
#include "host/io/snapshots.hpp"

#include <chrono>
#include <functional>
#include <memory>
#include <optional>
#include <string>

namespace segforce {

struct OutputOptions {
  double snapshot_interval = 0;       // s simulated between snapshots; 0: none
  bool contacts = false;              // the contact network in every snapshot
  double checkpoint_interval = 0;     // s simulated between checkpoints; 0: none by simulated time
  double checkpoint_wall = 1800;      // s wall-clock between checkpoints; 0: none by wall clock
  bool keep_checkpoint = false;       // end with a checkpoint of the final state and keep it
  std::string checkpoint;             // path; empty: OUTPUT (without .h5) + ".checkpoint.h5"
  std::string snapshot_dir;           // folder; empty: OUTPUT (without .h5) + "_snapshots"
  // From the command line, not the case:
  std::string restart;  // checkpoint to continue from
  double stop_at = -1;  // s on the run's clock: checkpoint there and stop, as on SIGTERM (< 0: never)
};

// Reads the [output] table (every field optional).
OutputOptions read_output_options(CaseReader& r);

// Default file names derived from the result path OUTPUT.h5.
std::string default_checkpoint_path(const std::string& output);
std::string default_snapshot_dir(const std::string& output);

class RunFiles {
 public:
  // Reads and checks the restart checkpoint when there is one (CaseError when it belongs to another
  // job or case), creates the result file OUTPUT.part with the run metadata and the resolved case,
  // and checks that the checkpoint and snapshot folders can be written, so that a wrong path stops
  // the run before it computes anything. `dt` converts the intervals to steps.
  RunFiles(const std::string& job, const std::string& output, const OutputOptions& options,
           const CaseReader& resolved, double dt);

  H5Output& result() { return *result_; }
  // The checkpoint to continue from (once; empty when the run starts afresh).
  std::optional<Checkpoint> take_restart() { return std::exchange(restart_, std::nullopt); }
  bool restarting() const { return restarted_; }

  // At the start of a fresh run: the snapshot of the initial state (when snapshots are on).
  void start(const Engine& e, long step, double time);
  // After every step of the run's clock: a snapshot when due; a checkpoint when due, when a stop
  // was asked or at the stop time, and then RunInterrupted. `save` fills the driver's state and
  // is called only when a checkpoint is written. A failed checkpoint stops the run with IoError
  // that says which checkpoint is kept.
  void after_step(const Engine& e, long step, double time, const std::function<void(DriverState&)>& save);
  // Wall-clock seconds of this run, earlier sessions included.
  double wall_s() const;
  // wall_time and status "finished" into the result, which is then committed (OUTPUT.part ->
  // OUTPUT). With keep_checkpoint a checkpoint of the final state is written first and kept
  // (to continue the run with a longer case, or to look at its end state); otherwise the
  // checkpoint is removed.
  void finish(const Engine& e, long step, double time, const std::function<void(DriverState&)>& save);

  const std::string& checkpoint_path() const { return checkpoint_; }
  const SnapshotWriter* snapshots() const { return snapshots_.get(); }

 private:
  // Marks the result failed (as far as the disk lets it) and throws IoError with the cause and
  // which checkpoint is left to continue from.
  [[noreturn]] void output_failed(const IoError& err);
  void write_checkpoint_now(const Engine& e, long step, double time, const std::function<void(DriverState&)>& save);

  std::string job_, output_, checkpoint_;
  OutputOptions opt_;
  std::map<std::string, std::string> case_fields_;
  std::unique_ptr<H5Output> result_;
  std::unique_ptr<SnapshotWriter> snapshots_;
  std::optional<Checkpoint> restart_;
  bool restarted_ = false;
  long snap_every_ = 0, ckpt_every_ = 0, stop_step_ = -1;
  long restarts_ = 0;
  double wall_before_ = 0;  // s, earlier sessions
  double last_good_time_ = -1;  // s on the run's clock of the checkpoint on disk (< 0: none)
  std::chrono::steady_clock::time_point start_, last_checkpoint_;
};

}  // namespace segforce
