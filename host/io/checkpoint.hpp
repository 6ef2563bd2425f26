#pragma once
// Checkpoints: the whole state of a run in one HDF5 file (docs/output-format.md, "Checkpoint
// files"): the engine (particles in gid order, rebuild positions, contact history, controls),
// the driver's own state (phase, accumulators, measurement buffers, controller state, RNG) and
// the resolved case it belongs to. Written as NAME.part, synced and renamed, so the file NAME
// is always a complete checkpoint: a kill -9 or a full disk during a write leaves the last one.
#include "host/io/h5.hpp"
#include "kernels/engine.hpp"

#include <cstdint>
#include <map>
#include <random>
#include <string>
#include <vector>

namespace segforce {

// What a driver keeps between steps besides the engine, by name.
struct DriverState {
  std::map<std::string, std::vector<double>> reals;
  std::map<std::string, std::vector<std::int64_t>> integers;
  std::map<std::string, std::string> texts;
};

// A driver lists its fields once, in `template <class A> void fields(A& a)` calling a(name, member)
// for each; StateWriter and StateReader walk that one list, so saving and loading cannot drift.
class StateWriter {
 public:
  explicit StateWriter(DriverState& s) : s_(s) {}
  void operator()(const std::string& name, const double& v) { s_.reals[name] = {v}; }
  void operator()(const std::string& name, const long& v) { s_.integers[name] = {v}; }
  void operator()(const std::string& name, const bool& v) { s_.integers[name] = {v ? 1 : 0}; }
  void operator()(const std::string& name, const std::vector<double>& v) { s_.reals[name] = v; }
  void operator()(const std::string& name, const std::string& v) { s_.texts[name] = v; }
  bool has(const std::string&) const { return true; }  // a writer writes every field

 private:
  DriverState& s_;
};

// Throws IoError naming the field when the checkpoint lacks it (a checkpoint of another job or
// of an older segforce).
class StateReader {
 public:
  explicit StateReader(const DriverState& s) : s_(s) {}
  void operator()(const std::string& name, double& v) const { v = one(s_.reals, name); }
  void operator()(const std::string& name, long& v) const { v = static_cast<long>(one(s_.integers, name)); }
  void operator()(const std::string& name, bool& v) const { v = one(s_.integers, name) != 0; }
  void operator()(const std::string& name, std::vector<double>& v) const { v = all(s_.reals, name); }
  void operator()(const std::string& name, std::string& v) const;
  bool has(const std::string& name) const {
    return s_.reals.count(name) || s_.integers.count(name) || s_.texts.count(name);
  }

 private:
  template <class T>
  static const std::vector<T>& all(const std::map<std::string, std::vector<T>>& m, const std::string& name) {
    auto it = m.find(name);
    if (it == m.end()) throw IoError("the checkpoint has no driver field " + name);
    return it->second;
  }
  template <class T>
  static T one(const std::map<std::string, std::vector<T>>& m, const std::string& name) {
    const auto& v = all(m, name);
    if (v.size() != 1) throw IoError("the checkpoint's driver field " + name + " is not a single value");
    return v[0];
  }
  const DriverState& s_;
};

struct Checkpoint {
  std::string job;                                 // "settle", "shear", "intruder"
  long step = 0;                                   // steps of the run's clock (all phases)
  double time = 0;                                 // s, the run's clock
  std::map<std::string, std::string> case_fields;  // the resolved case
  EngineState engine;
  DriverState driver;
  // Read back only: who wrote it.
  std::string written_by;  // "segforce VERSION (COMMIT), BACKEND"
  std::string backend;
};

// A random engine's state as text and back (the standard's stream format), for driver fields.
std::string rng_text(const std::mt19937_64& rng);
void set_rng(std::mt19937_64& rng, const std::string& text);

// Writes the checkpoint atomically; IoError (naming the path and the system's reason) on failure,
// in which case PATH.part is removed and an earlier PATH stays as it was.
void write_checkpoint(const std::string& path, const Checkpoint& c);
// Reads a checkpoint; IoError naming the path and what is wrong for anything else.
Checkpoint read_checkpoint(const std::string& path);

}  // namespace segforce
