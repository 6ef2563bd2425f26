#pragma once
// Analysis of campaign results tables: the f(R) fit (segforce fit), the force model read back
// from a fit file (segforce predict), the phase diagram against untethered runs (segforce phase).
#include "host/campaign/table.hpp"
#include "host/measure/segregation.hpp"

#include <string>
#include <vector>

namespace segforce {

// The points of the f(R) fit: finished tethered members with a finite F / (phi rho g V_i) and an
// error > 0; members with a frictionless (mu_i != mu) intruder only with all_friction.
struct FitData {
  std::vector<double> R, y, sy, phi, phi_err;
  std::vector<std::string> names;
};
FitData f_fit_data(const std::vector<ResultsTable>& tables, bool all_friction = false);

struct CampaignFit {
  FitResult fit;
  FShape shape, paper_shape;
  ValueError phi;      // mean bulk packing fraction of the fitted members, standard error of that mean
  ValueError inv_phi;  // 1 / phi: what f(1) should be
  FitData data;
  std::vector<std::string> tables;
};
// `fixed`: values for (c1, c2, R1, R2), NaN = free (fit_f_of_R).
CampaignFit fit_campaign(const std::vector<ResultsTable>& tables, const std::vector<std::string>& paths,
                         bool all_friction = false, const std::vector<double>& fixed = {});
void write_campaign_fit(const CampaignFit& f, const std::string& path);
std::string campaign_fit_text(const CampaignFit& f);

// The model of a fit file (parameters, covariance, phi); throws IoError.
ForceModel read_force_model(const std::string& fit_path);

// Finished untethered members as phase-diagram entries.
std::vector<PhaseEntry> phase_entries(const std::vector<ResultsTable>& tables);
std::string phase_text(const PhaseComparison& c, const ForceModel& m);

}  // namespace segforce
