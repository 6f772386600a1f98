#ifndef OMM_AXES_CORE_PHYSICS_HELPERS_H_
#define OMM_AXES_CORE_PHYSICS_HELPERS_H_

/* Helpers of the core's ctest programs: checks, random frames, bodies of every kind, random states. */

#include "CoreTestForces.h"
#include "omm_axes/BodySteps.h"
#include <cmath>
#include <cstdio>
#include <random>
#include <string>
#include <vector>

namespace OmmAxes {
namespace {

int failures = 0;

inline void check(bool condition, const std::string& what, double value, double bound) {
    std::printf("%-4s %-70s %.3e (bound %.3e)\n", condition ? "ok" : "FAIL", what.c_str(), value, bound);
    if (!condition)
        failures++;
}

inline double orthonormality(const double* axes) {
    double worst = 0.0;
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            double g = 0.0;
            for (int d = 0; d < 3; d++)
                g += axes[3 * i + d] * axes[3 * j + d];
            worst = std::fmax(worst, std::fabs(g - (i == j ? 1.0 : 0.0)));
        }
    return worst;
}

/** Rotation matrix about the unit vector n by angle phi (Rodrigues), applied to v. */
inline void rotate(const double* n, double phi, const double* v, double* out) {
    const double c = std::cos(phi), s = std::sin(phi);
    const double nv = n[0] * v[0] + n[1] * v[1] + n[2] * v[2];
    const double cross[3] = {n[1] * v[2] - n[2] * v[1], n[2] * v[0] - n[0] * v[2], n[0] * v[1] - n[1] * v[0]};
    for (int d = 0; d < 3; d++)
        out[d] = c * v[d] + s * cross[d] + (1.0 - c) * nv * n[d];
}

inline void randomAxes(std::mt19937_64& rng, double* axes) {
    std::normal_distribution<double> normal;
    double n[3] = {normal(rng), normal(rng), normal(rng)};
    const double size = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    for (double& x : n)
        x /= size;
    const double phi = 3.0 * normal(rng);
    const double identity[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    for (int k = 0; k < 3; k++)
        rotate(n, phi, identity + 3 * k, axes + 3 * k);
}

/** A body from sites: masses, body coordinates (principal, so lambdas are the diagonal sums). */
inline void addBody(BodyData& data, const std::vector<double>& masses, const std::vector<double>& coordinates,
                    int numAxes) {
    double mass = 0.0, lambda[3] = {0.0, 0.0, 0.0};
    for (std::size_t s = 0; s < masses.size(); s++) {
        mass += masses[s];
        for (int k = 0; k < 3; k++)
            lambda[k] += masses[s] * coordinates[3 * s + k] * coordinates[3 * s + k];
        data.siteMasses.push_back(masses[s]);
    }
    if (data.siteStart.empty())
        data.siteStart.push_back(0);
    data.siteStart.push_back(data.siteStart.back() + static_cast<int>(masses.size()));
    data.masses.push_back(masses.size() == 1 ? masses[0] : mass);
    data.numAxes.push_back(numAxes);
    for (int k = 0; k < 3; k++)
        data.lambdas.push_back(k < numAxes ? lambda[k] : 0.0);
    data.bodyCoordinates.insert(data.bodyCoordinates.end(), coordinates.begin(), coordinates.end());
}

/**
 * Bodies of every kind in their principal frames: a free particle, a linear body with a massless site on
 * its line, a planar body with massless sites off its plane, and an asymmetric 3-D body. Coordinates are
 * principal (sum_i m_i x_ij x_ik = 0 for j != k) and centred by construction.
 */
inline BodyData mixedBodies() {
    BodyData data;
    addBody(data, {20.0}, {0, 0, 0}, 0);
    addBody(data, {12.0, 16.0, 0.0}, {0.064, 0, 0, -0.048, 0, 0, 0.01, 0, 0}, 1);
    addBody(data, {2.0, 2.0, 1.0, 1.0, 0.0, 0.0},
            {0.1, 0, 0, -0.1, 0, 0, 0, 0.08, 0, 0, -0.08, 0, 0.03, 0, 0.05, 0.03, 0, -0.05}, 2);
    addBody(data, {3.0, 3.0, 2.0, 2.0, 1.0, 1.0},
            {0.12, 0, 0, -0.12, 0, 0, 0, 0.09, 0, 0, -0.09, 0, 0, 0, 0.05, 0, 0, -0.05}, 3);
    data.finalize();
    return data;
}

inline BodyState randomState(const BodyData& bodies, unsigned seed, double speed) {
    std::mt19937_64 rng(seed);
    std::normal_distribution<double> normal;
    BodyState state;
    state.resize(bodies.getNumBodies());
    for (int b = 0; b < bodies.getNumBodies(); b++) {
        for (int d = 0; d < 3; d++) {
            state.centers[3 * b + d] = 0.3 * normal(rng);
            state.momenta[3 * b + d] = speed * std::sqrt(bodies.masses[b]) * normal(rng);
            state.angular[3 * b + d] = speed * std::sqrt(bodies.inertia[3 * b + d]) * 3.0 * normal(rng);
        }
        if (bodies.numAxes[b] > 0)
            randomAxes(rng, &state.axes[9 * b]);
        if (bodies.numAxes[b] == 1) {
            linearFrame(&state.axes[9 * b]);
            state.angular[3 * b] = 0.0;
        }
        if (bodies.numAxes[b] == 0)
            for (int k = 0; k < 3; k++)
                state.angular[3 * b + k] = 0.0;
    }
    return state;
}

inline SiteForceFunction testForces(const TestForce& force) {
    return [&force](const std::vector<double>& sites, std::vector<double>& forces) {
        force.forces(sites, forces);
    };
}

inline double maxDifference(const std::vector<double>& a, const std::vector<double>& b) {
    double worst = 0.0;
    for (std::size_t j = 0; j < a.size(); j++)
        worst = std::fmax(worst, std::fabs(a[j] - b[j]));
    return worst;
}

inline std::vector<double> sitesOf(const BodyData& bodies, const BodyState& state) {
    std::vector<double> sites(3 * static_cast<std::size_t>(bodies.getNumSites()));
    for (int b = 0; b < bodies.getNumBodies(); b++)
        splittingSites(bodies, state, b, sites.data(), nullptr);
    return sites;
}

} // namespace

} // namespace OmmAxes

#endif // OMM_AXES_CORE_PHYSICS_HELPERS_H_
