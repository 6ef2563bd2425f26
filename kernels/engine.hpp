#pragma once
// The engine: S >= 1 independent systems in one set of arrays, advanced by the same kernel
// launches. It owns the device state and knows nothing of files or cases; the host side
// (host/) builds the systems, sets the controls between steps and reads reductions.
#include "kernels/contact_forces.hpp"
#include "kernels/contact_network.hpp"
#include "kernels/integrate.hpp"
#include "kernels/neighbors.hpp"
#include "kernels/profiles.hpp"
#include "kernels/reductions.hpp"

#include <array>
#include <string>
#include <vector>

namespace segforce {

struct EngineConfig {
  double dt = 1e-5;          // s; the time step of every system whose SystemSpec::dt is 0
  double skin = 0;           // m; 0 picks 0.2 x the median radius of system 0
  bool synchronised = true;  // Vyas et al. 2025 velocity split (see hertz_mindlin.hpp)
  double large_ratio = 1.6;  // a particle is "large" above large_ratio x its system's median radius
  // Thresholds on a system's largest overlap over the smaller radius of its pair: warn above
  // overlap_warn; check() throws above overlap_stop (a case's numerics.overlap_stop; see
  // docs/physics.md, "The overlap stop")
  double overlap_warn = 0.01, overlap_stop = 0.15;
  // Contact-force scheme (contact_forces.hpp): automatic is default_force_scheme() (scatter on
  // CPUs, gather on GPUs). Every scheme gives the same trajectory.
  ForceScheme force_scheme = ForceScheme::automatic;
  // The scatter scheme's ranges of order keys done at once (PairBuffer::chunks); 0: the
  // execution space's concurrency (its thread count on the host). The trajectory does not
  // depend on it.
  index_t scatter_chunks = 0;
  bool scatter_reverse = false;  // for tests: PairBuffer::reverse
  // The rebuild test measures displacements from the affine field that carries each system's
  // rigid wall (DriftFrame, kernels/integrate.hpp); false: from rest, max|x - x0| <= skin / 2.
  // Either way the list holds every touching pair and the trajectory is the same; the frame
  // rebuilds a sheared cell less often.
  bool sheared_frame = true;
};

struct ParticleSpec {
  Vec3 x, v, w;
  double radius = 0;
  double density = 0;  // kg/m^3
  int material = 0;
  Mobility mobility = MOBILE;
  std::uint8_t flags = FLAG_NONE;
};

struct SystemSpec {
  double lo[3] = {0, 0, 0};   // box origin; z: bottom of the cell grid
  double len[3] = {1, 1, 1};  // periodic lengths in x, y; height of the cell grid in z
  // s; 0: EngineConfig::dt. Systems of one engine may step with different time steps: each step
  // advances every system by its own dt, so that system s is at time step_count() dt_s, and its
  // trajectory is bitwise the one it has alone.
  double dt = 0;
  // m; 0: EngineConfig::skin. The list holds the pairs of system s within r_i + r_j + skin_s and
  // is rebuilt (for all systems) when any system has moved half its own skin: a system whose
  // spheres move farther per step (a larger dt) can be given a larger skin, so that it does not
  // set the rebuild pace of the others. The trajectory does not depend on any skin.
  double skin = 0;
  SystemControl control;
  std::vector<ParticleSpec> particles;
};

// The engine's whole dynamic state on the host, in gid order (entry g is the particle of gid g):
// what a checkpoint holds. Restored into an engine built from the same particles, the run goes on
// bitwise as if it had never stopped (Engine::restore says how).
struct EngineState {
  long step = 0, rebuilds = 0;
  std::vector<double> x, v, w, f, t;  // 3 per particle: m, m/s, rad/s, N (last forces), N m
  std::vector<double> x_build;        // 3 per particle: positions at the last neighbour rebuild, m
  std::vector<double> radius, mass, inertia;  // m, kg, kg m^2
  std::vector<std::uint8_t> material, mobility, flags;
  std::vector<index_t> system;
  // The contact history: every neighbour slot whose tangential spring is not +0.0 (bit pattern),
  // as the gid pair (i, j), ascending, and i's copy of the spring (m, 3 per pair). A slot left
  // out holds +0.0, which is what the rebuild gives a slot without history.
  std::vector<gid_t> spring_pairs;  // 2 per pair
  std::vector<double> springs;      // 3 per pair
  // Each particle's order key (ParticleState::okey); empty (a checkpoint of an older version,
  // whose rows were in gid order) reads as okey = gid, so that the restored engine sums as that
  // version did. (An engine built afresh from its particles, as an intruder run's phase B is
  // from phase A's beds, draws new keys: such a run does not continue as the old version's.)
  std::vector<gid_t> okey;
  std::vector<SystemControl> controls;  // per system
  // Per system, the rigid wall's displacement since the last rebuild (DriftFrame::shift, 3 per
  // system, m); empty (a checkpoint of an older version) reads as zeros, which is safe too (any
  // frame is; the next step rebuilds if the spheres have moved half the skin since).
  std::vector<double> frame_shift;
  std::size_t particles() const { return radius.size(); }
};

// The largest skin (m) an engine with this large_ratio (EngineConfig) accepts for system `sp`,
// below which its checks pass: its largest two mobile spheres and the skin within half the
// periodic box, three cells of 2 r_bin + skin along x and y. (The engine refuses a system above it
// with the check's own message.) +inf for a system without particles.
double largest_skin(const SystemSpec& sp, double large_ratio);

// The particles of system `s` of a saved state as specs (gid order), to rebuild an engine with
// exactly these particles; the density is recovered from mass and radius. The new engine draws
// its own order keys; restore() gives it the saved ones.
std::vector<ParticleSpec> particles_of(const EngineState& state, index_t s);

// The saved state of some of its systems only (`keep`: ascending system indices), renumbered
// 0, 1, ... in that order, with gids renumbered to stay contiguous per system: what an engine
// built from just those systems (particles_of the result) restores and continues bitwise, since
// no system's trajectory depends on the others of its batch.
EngineState systems_of(const EngineState& state, const std::vector<index_t>& keep);

// Per-system diagnostics (one reduction pass).
struct Diagnostics {
  double kinetic_translational = 0;  // J, mobile particles
  double kinetic_rotational = 0;     // J
  double elastic = 0;                // J, contact springs (normal + tangential)
  double contacts = 0;               // touching pairs
  double max_overlap_ratio = 0;      // max delta / min(r_i, r_j)
  double momentum[3] = {0, 0, 0};    // kg m/s, mobile particles
  double nonfinite_gid = -1;         // highest gid with a non-finite position/velocity, or -1
  double z_min_mobile = 0;           // m, lowest mobile centre (lost-particle check)
  double z_max_mobile = 0;           // m, highest mobile centre (the drivers' lid check, lid_crossing)
};

class Engine {
 public:
  Engine(const EngineConfig& config, const MaterialTable& materials, const std::vector<SystemSpec>& systems);

  // One velocity-Verlet step: half kick + drift, rebuild if needed, forces, half kick.
  void step();
  void run(long steps) {
    for (long k = 0; k < steps; ++k) step();
  }

  // Controls: edit on the host, then push (a few scalars per system).
  SystemControl& control(index_t s) { return controls_host_[s]; }
  void push_controls();

  std::vector<Diagnostics> diagnostics() const;
  // Sum of contact forces on the RIGID particles of each system (the top wall's load), N.
  std::vector<Vec3> rigid_force() const { return wall_force(RIGID); }
  // The same for the particles of any mobility (FROZEN: the bottom wall), N.
  std::vector<Vec3> wall_force(Mobility which) const;
  // Positions of the FLAG_TETHERED particle of each system (NaN when it has none).
  std::vector<Vec3> tethered_position() const;
  // Checks diagnostics against the overlap and finiteness limits; throws with the particle
  // and step named. Returns a warning text (empty if none).
  std::string check(const std::vector<Diagnostics>& d) const;

  void force_rebuild() { rebuild(); }

  // Host copy of the whole dynamic state (device-to-host copies of every array; for checkpoints).
  EngineState save() const;
  // Continues from a saved state. The engine must hold the same particles (built from the same
  // systems, or from particles_of the state): same count, systems, radii and mobilities, else
  // std::invalid_argument. The neighbour list is rebuilt from the saved positions of the last
  // rebuild, which gives the sorted order and list of the interrupted run exactly, and carries
  // the saved springs over; then the current positions are put in. Step and rebuild counters,
  // forces and controls are the saved ones, so the next step() is the one the run would have made.
  // A refused state leaves the engine as it was, bit for bit. The state holds no skins: each
  // system's skin is this engine's (SystemSpec::skin), and it must be at least the saving engine's,
  // or a saved spring of a pair now beyond the list's cut may find no slot, and the state is
  // refused (a repack keeps every system's spec, skin included).
  void restore(const EngineState& state);

  // Adds this instant's z-profile slab sums (kernels/profiles.hpp) into acc (S x nslab x NCOL);
  // `scratch` is the caller's, kept between calls (sized on first use).
  void accumulate_profiles(const Kokkos::View<ProfileSpec*, MemSpace>& spec, const ProfileView& acc,
                           ProfileView& scratch) const {
    sync_springs();
    segforce::accumulate_profiles(state_, list_, geom_, force_params_, spec, acc, scratch, all_plan_, index_of_gid_);
  }

  // Touching partners per particle and, with `pairs`, the touching pairs with their normal forces.
  ContactNetwork contact_network(bool pairs) const {
    sync_springs();
    return segforce::contact_network(state_, list_, geom_, force_params_, index_of_gid_, pairs);
  }

  const ParticleState& state() const { return state_; }
  ParticleState& state() { return state_; }
  // The neighbour list with every slot's spring current (pair-once, scatter and sliced write them on demand).
  const NeighborList& neighbors() const {
    sync_springs();
    return list_;
  }
  // The force scheme in use (config().force_scheme with automatic resolved).
  ForceScheme force_scheme() const { return scheme_; }
  bool pair_once() const { return scheme_ == ForceScheme::pair_once; }
  bool sliced() const { return scheme_ == ForceScheme::sliced; }
  bool scatter() const { return scheme_ == ForceScheme::scatter; }
  // The schemes that keep a row per pair (PairBuffer): pair-once and scatter.
  bool pair_rows() const { return pair_once() || scatter(); }
  const IndexView& index_of_gid() const { return index_of_gid_; }
  index_t nsystems() const { return static_cast<index_t>(geom_host_.size()); }
  const SystemGeometry& geometry(index_t s) const { return geom_host_[s]; }
  // Every system's geometry on the device, for kernels of other classes (kernels/intruder_stats.hpp).
  const GeometryView& geometries() const { return geom_; }
  const EngineConfig& config() const { return config_; }
  long step_count() const { return step_; }
  long rebuild_count() const { return rebuilds_; }
  // System s's time step and time (step_count() of its time steps), s.
  double dt(index_t s) const { return geom_host_[s].dt; }
  double time(index_t s) const { return step_ * geom_host_[s].dt; }
  // System 0's time: every system's where they share one dt.
  double time() const { return time(0); }
  std::size_t device_bytes() const;

 private:
  void rebuild();
  // The contact history as save() writes it (EngineState::spring_pairs and springs).
  void saved_springs(std::vector<gid_t>& pairs, std::vector<double>& springs) const;

  EngineConfig config_;
  ForceParams force_params_;
  std::vector<SystemGeometry> geom_host_;
  std::vector<SystemControl> controls_host_;
  GeometryView geom_;
  ControlView control_;
  // Its host mirror, made once: push_controls runs every step, and a mirror of a device View is
  // an allocation each time it is made.
  decltype(Kokkos::create_mirror_view(ControlView())) control_mirror_;
  ParticleState state_, scratch_;
  CellBins bins_;
  NeighborList list_, old_list_;
  ForceScheme scheme_ = ForceScheme::gather;  // the force scheme in use (config_.force_scheme resolved)
  PairBuffer pairs_;        // pair-once and scatter only
  const PairBuffer* pair_buffer() const { return pair_rows() ? &pairs_ : nullptr; }
  SlicedRows rows_;         // sliced only
  const SlicedRows* sliced_rows() const { return sliced() ? &rows_ : nullptr; }
  // Pair-once and scatter advance the springs in pairs_ only, the sliced scheme the bed rows' in rows_;
  // list_.xi is current when this is true.
  // sync_springs() makes it so (every reader of list_.xi calls it first).
  mutable bool springs_in_slots_ = true;
  void sync_springs() const;
  IndexView index_of_gid_;
  IndexView index_of_key_;  // scatter only: the index of each order key, current after every rebuild
  ReductionPlan all_plan_, rigid_plan_, frozen_plan_, tether_plan_;
  DriftFrameView frames_;  // per system; shift[frame_read_] is the wall's displacement so far
  int frame_read_ = 0;
  ScalarView drift_scratch_;  // kick_drift's per-team maxima (sized there)
  Vec3View v_next_, w_next_;  // gather scheme: the kicked velocities, swapped with state_.v, .w each step
  void reset_frames();     // at each rebuild: D = 0, H from the new rebuild positions
  long step_ = 0, rebuilds_ = 0;
};

}  // namespace segforce
