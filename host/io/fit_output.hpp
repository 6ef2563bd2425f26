#pragma once
// A FitResult (host/measure/fit.hpp) into an output file and as text: parameters, standard
// errors (unscaled and scaled by sqrt(chi2/dof)), covariance and correlations.
#include "host/io/h5.hpp"
#include "host/measure/fit.hpp"

#include <string>

namespace segforce {

// Attributes on `group` (model, ok, message, points, dof, chi2, reduced_chi2, NAME, NAME_err,
// NAME_err_scaled, cov_A_B) and the dataset GROUP/covariance.
void write_fit(H5Output& out, const std::string& group, const FitResult& f);

// Several lines: the model, chi2/dof, each parameter with its errors, the correlations.
std::string fit_text(const FitResult& f);

}  // namespace segforce
