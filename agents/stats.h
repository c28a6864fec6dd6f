// Student's t distribution, shared by the study analysis and the training reports.
#pragma once

namespace goat::agents {

double StudentTCdf(double t, double df);       // P(T ≤ t)
double StudentTQuantile(double p, double df);  // the t with P(T ≤ t) = p

}  // namespace goat::agents
