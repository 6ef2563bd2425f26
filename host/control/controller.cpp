#include "host/control/controller.hpp"

namespace segforce {

void Controller::add(index_t system, std::unique_ptr<ControlTerm> term) {
  terms_.emplace_back(system, std::move(term));
}

void Controller::update(Engine& e) {
  ControlInputs in;
  bool need_force = false;
  for (const auto& t : terms_) need_force = need_force || t.second->needs_rigid_force();
  if (need_force) in.rigid_force = e.rigid_force();
  for (auto& t : terms_) {
    in.time = e.time(t.first);
    in.dt = e.dt(t.first);
    t.second->update(t.first, in, e.control(t.first));
  }
  e.push_controls();
}

void Controller::renumber_systems(const std::vector<index_t>& new_index) {
  std::vector<std::pair<index_t, std::unique_ptr<ControlTerm>>> kept;
  for (auto& t : terms_) {
    if (t.first < 0 || static_cast<std::size_t>(t.first) >= new_index.size())
      throw std::invalid_argument("Controller::renumber_systems: no new index for system " + std::to_string(t.first));
    const index_t s = new_index[static_cast<std::size_t>(t.first)];
    if (s >= 0) kept.emplace_back(s, std::move(t.second));
  }
  terms_ = std::move(kept);
}

std::vector<double> Controller::state() const {
  std::vector<double> out;
  for (const auto& t : terms_) {
    const auto s = t.second->state();
    out.insert(out.end(), s.begin(), s.end());
  }
  return out;
}

void Controller::set_state(const std::vector<double>& s) {
  std::size_t k = 0;
  for (auto& t : terms_) {
    const std::size_t n = t.second->state().size();
    if (k + n > s.size()) throw std::invalid_argument("Controller::set_state: too few values for " + t.second->name());
    t.second->set_state(std::vector<double>(s.begin() + k, s.begin() + k + n));
    k += n;
  }
  if (k != s.size()) throw std::invalid_argument("Controller::set_state: more values than the terms hold");
}

void ServoWallTerm::set_state(const std::vector<double>& s) {
  if (s.size() != 3) throw std::invalid_argument("servo_wall: state must be (height, velocity, force)");
  z_ = s[0];
  vz_ = s[1];
  f_ = s[2];
}

void ServoWallTerm::update(index_t s, const ControlInputs& in, SystemControl& c) {
  // The device moved the wall by the velocity set at the last update over the last interval;
  // advance the host's copy of its height the same way, then set the velocity for the next.
  f_ = in.rigid_force[s].z;
  const double load = p_.pressure * p_.area;
  const double damping = p_.damping_time > 0 ? p_.mass / p_.damping_time : 0.0;
  // Semi-implicit in the damping: stable for any damping_time.
  vz_ = (vz_ + in.dt * (f_ - load) / p_.mass) / (1.0 + in.dt * damping / p_.mass);
  if (p_.max_speed > 0) vz_ = vz_ > p_.max_speed ? p_.max_speed : (vz_ < -p_.max_speed ? -p_.max_speed : vz_);
  c.rigid_velocity[0] = p_.ramp.factor(in.time) * p_.gammadot * (z_ - p_.z_bottom);
  c.rigid_velocity[1] = 0;
  c.rigid_velocity[2] = vz_;
  z_ += in.dt * vz_;
}

}  // namespace segforce
