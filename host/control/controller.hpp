#pragma once
// The host controller: a list of terms, each of which reads a few reductions of its system
// (wall force, nothing else) and writes that system's SystemControl before the next step.
// Gravity, the stabilising force, the servo-controlled top wall and the intruder tether share
// this one interface, so a case lists the terms it uses.
#include "kernels/engine.hpp"

#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

namespace segforce {

// What terms may read, computed once per controller update for all systems.
struct ControlInputs {
  std::vector<Vec3> rigid_force;  // bed force on each system's top wall, N
  double time = 0;                // s: the term's system's time (Engine::time(s))
  double dt = 0;                  // s: its time step, the time until the next update
};

class ControlTerm {
 public:
  virtual ~ControlTerm() = default;
  virtual std::string name() const = 0;
  virtual bool needs_rigid_force() const { return false; }
  // Update the control of system s from the inputs (called every controller update).
  virtual void update(index_t s, const ControlInputs& in, SystemControl& c) = 0;
  // The term's own state between updates (for checkpoints); empty for terms that have none.
  virtual std::vector<double> state() const { return {}; }
  virtual void set_state(const std::vector<double>& s) {
    if (!s.empty()) throw std::invalid_argument(name() + ": this control term has no state to restore");
  }
};

class Controller {
 public:
  void add(index_t system, std::unique_ptr<ControlTerm> term);
  // Runs every term, then pushes the controls to the device (a few scalars per system). Called
  // before each step: a term sees its own system's time and time step (systems of one engine may
  // have different ones).
  void update(Engine& e);
  const std::vector<std::pair<index_t, std::unique_ptr<ControlTerm>>>& terms() const { return terms_; }
  // Every term's state, in term order, end to end; set_state splits it by the terms' sizes.
  std::vector<double> state() const;
  void set_state(const std::vector<double>& s);
  // After the engine was rebuilt with some systems only: system s becomes new_index[s]; the terms
  // of systems mapped to -1 go (the others keep their state and their order).
  void renumber_systems(const std::vector<index_t>& new_index);

 private:
  std::vector<std::pair<index_t, std::unique_ptr<ControlTerm>>> terms_;
};

// Constant gravity g along -z.
class GravityTerm : public ControlTerm {
 public:
  explicit GravityTerm(double g) : g_(g) {}
  std::string name() const override { return "gravity"; }
  void update(index_t, const ControlInputs&, SystemControl& c) override {
    c.gravity[0] = c.gravity[1] = 0;
    c.gravity[2] = -g_;
  }

 private:
  double g_;
};

// The start of a shear: the rate grows linearly from 0 at time `start` to its full value at
// start + duration (s), so that neither the lid nor the stabilising force jumps to full speed in
// one step. duration 0: full rate at once.
struct ShearRamp {
  double start = 0, duration = 0;
  double factor(double t) const {
    if (duration <= 0 || t >= start + duration) return 1.0;
    return t <= start ? 0.0 : (t - start) / duration;
  }
};

// F_x = (m / tau_s) (gammadot (z - z_bottom) - u_x) on every mobile particle, gammadot ramped.
class StabilisingTerm : public ControlTerm {
 public:
  StabilisingTerm(double gammadot, double tau_s, double z_bottom, ShearRamp ramp = {})
      : gd_(gammadot), tau_(tau_s), z0_(z_bottom), ramp_(ramp) {}
  std::string name() const override { return "stabilising_force"; }
  void update(index_t, const ControlInputs& in, SystemControl& c) override {
    c.stab_gammadot = gd_ * ramp_.factor(in.time);
    c.stab_inv_tau = 1.0 / tau_;
    c.stab_z_ref = z0_;
  }

 private:
  double gd_, tau_, z0_;
  ShearRamp ramp_;
};

// F = -(m / tau) v on every mobile particle (tau = 0: off): while a pour is loaded, it caps the
// fall speed at g tau, so that the spheres land on the floor and on each other gently.
class DragTerm : public ControlTerm {
 public:
  explicit DragTerm(double tau) : tau_(tau) {}
  std::string name() const override { return "drag"; }
  void update(index_t, const ControlInputs&, SystemControl& c) override { c.drag_inv_tau = tau_ > 0 ? 1.0 / tau_ : 0.0; }

 private:
  double tau_;
};

// The top wall: moves rigidly at u_w = gammadot H in x (ramped in by Params::ramp) (H its height above the bottom wall) and
// in z as a lid of mass M under the bed force and the load P0 A, with viscous damping c_w:
//   M dv/dt = F_bed - P0 A - c_w v,
// so that in steady state the time-averaged bed force equals P0 A exactly. The lid's own mass
// (`mass`) sets how fast it follows; the damping keeps it from ringing on the bed's stiffness.
class ServoWallTerm : public ControlTerm {
 public:
  struct Params {
    double pressure = 600;   // P0, Pa
    double area = 0;         // L W, m^2
    double gammadot = 0;     // 1/s (0: no shear)
    double z_bottom = 0;     // m, plane of the bottom wall
    double mass = 0;         // kg, lid mass
    double damping_time = 0; // s, c_w = M / damping_time (0: none)
    double max_speed = 0;    // m/s, cap on the lid's vertical speed (0: none); keeps the first
                             // impact on a loose pour gentle at high P0
    ShearRamp ramp;          // how u_w reaches gammadot H
  };
  ServoWallTerm(const Params& p, double z_wall, double vz = 0) : p_(p), z_(z_wall), vz_(vz) {}
  std::string name() const override { return "servo_wall"; }
  bool needs_rigid_force() const override { return true; }
  void update(index_t s, const ControlInputs& in, SystemControl& c) override;
  std::vector<double> state() const override { return {z_, vz_, f_}; }
  void set_state(const std::vector<double>& s) override;
  double height() const { return z_; }
  double velocity() const { return vz_; }
  double last_force() const { return f_; }

 private:
  Params p_;
  double z_;       // m, the wall's reference plane (tracks the device's rigid motion exactly)
  double vz_ = 0;  // m/s
  double f_ = 0;   // N, last bed force read
};

// Vertical spring on the FLAG_TETHERED particle: F_z = -k (z - z0).
class TetherTerm : public ControlTerm {
 public:
  TetherTerm(double k, double z0) : k_(k), z0_(z0) {}
  std::string name() const override { return "tether"; }
  void update(index_t, const ControlInputs&, SystemControl& c) override {
    c.tether_k = k_;
    c.tether_z0 = z0_;
  }

 private:
  double k_, z0_;
};

}  // namespace segforce
