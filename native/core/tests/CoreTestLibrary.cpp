/*
 * A C interface to the core for the tests (tests/native/test_core_against_python.py drives it with ctypes):
 * flat float64 arrays in the layout of BodyData.h, one body set held at a time (not thread-safe).
 */

#include "CoreTestForces.h"
#include "omm_axes/BodySteps.h"
#include "omm_axes/BodyThermostats.h"
#include "omm_axes/PaperScheme.h"
#include <cstdint>
#include <exception>
#include <stdexcept>
#include <string>

using namespace OmmAxes;

namespace {

BodyData bodies;
std::string lastError;

} // namespace

extern "C" {

const char* oac_last_error() {
    return lastError.c_str();
}

int oac_set_bodies(int n, const double* masses, const int* numAxes, const double* lambdas, const int* siteStart,
                   const double* coordinates, const double* siteMasses) {
    try {
        BodyData data;
        data.masses.assign(masses, masses + n);
        data.numAxes.assign(numAxes, numAxes + n);
        data.lambdas.assign(lambdas, lambdas + 3 * n);
        data.siteStart.assign(siteStart, siteStart + n + 1);
        const int sites = siteStart[n];
        data.bodyCoordinates.assign(coordinates, coordinates + 3 * sites);
        data.siteMasses.assign(siteMasses, siteMasses + sites);
        data.finalize();
        bodies = data;
        return 0;
    }
    catch (const std::exception& error) {
        lastError = error.what();
        return -1;
    }
}

void oac_inertia(double* out) {
    for (std::size_t j = 0; j < bodies.inertia.size(); j++)
        out[j] = bodies.inertia[j];
}

void oac_site_positions(const double* centers, const double* axes, double* sites) {
    for (int b = 0; b < bodies.getNumBodies(); b++)
        sitePositions(bodies, b, centers + 3 * b, axes + 9 * b, sites, nullptr);
}

void oac_site_positions_indexed(const double* centers, const double* axes, const int* index, double* sites) {
    for (int b = 0; b < bodies.getNumBodies(); b++)
        sitePositions(bodies, b, centers + 3 * b, axes + 9 * b, sites, index);
}

void oac_site_velocities(const double* centerVelocities, const double* axesVelocity, double* velocities) {
    for (int b = 0; b < bodies.getNumBodies(); b++)
        siteVelocities(bodies, b, centerVelocities + 3 * b, axesVelocity + 9 * b, velocities, nullptr);
}

void oac_generalized_forces(const double* axes, const double* siteForces, double* centerForces, double* axisForces) {
    for (int b = 0; b < bodies.getNumBodies(); b++)
        generalizedForces(bodies, b, axes + 9 * b, siteForces, nullptr, centerForces + 3 * b, axisForces + 9 * b);
}

void oac_generalized_forces_indexed(const double* axes, const double* siteForces, const int* index,
                                    double* centerForces, double* axisForces) {
    for (int b = 0; b < bodies.getNumBodies(); b++)
        generalizedForces(bodies, b, axes + 9 * b, siteForces, index, centerForces + 3 * b, axisForces + 9 * b);
}

void oac_torques(int n, const double* axes, const double* axisForces, double* out) {
    for (int b = 0; b < n; b++)
        torques(axes + 9 * b, axisForces + 9 * b, out + 3 * b);
}

void oac_kick(const double* axes, const double* centerForces, const double* axisForces, double duration,
              double* momenta, double* angular) {
    for (int b = 0; b < bodies.getNumBodies(); b++)
        kick(bodies.numAxes[b], axes + 9 * b, centerForces + 3 * b, axisForces + 9 * b, duration, momenta + 3 * b,
             angular + 3 * b);
}

void oac_translate(double duration, const double* momenta, double* centers) {
    for (int b = 0; b < bodies.getNumBodies(); b++)
        translate(bodies.masses[b], momenta + 3 * b, duration, centers + 3 * b);
}

void oac_rotor_flow(double duration, double* axes, double* angular) {
    for (int b = 0; b < bodies.getNumBodies(); b++)
        rotorFlow(bodies.numAxes[b], &bodies.inertia[3 * b], &bodies.lambdas[3 * b], duration, axes + 9 * b,
                  angular + 3 * b);
}

void oac_principal_axis_rotation(int n, const double* inertia, int axis, double duration, double* axes,
                                 double* angular) {
    for (int b = 0; b < n; b++)
        principalAxisRotation(inertia + 3 * b, axis, duration, axes + 9 * b, angular + 3 * b);
}

void oac_linear_rotor_rotation(int n, const double* lambdas, const double* angular, double duration, double* axes) {
    for (int b = 0; b < n; b++)
        linearRotorRotation(lambdas[b], angular + 3 * b, duration, axes + 9 * b);
}

void oac_angular_momenta_from_velocities(const double* axes, const double* axesVelocity, double* angular) {
    for (int b = 0; b < bodies.getNumBodies(); b++)
        angularMomentaFromVelocities(bodies.numAxes[b], &bodies.lambdas[3 * b], axes + 9 * b, axesVelocity + 9 * b,
                                     angular + 3 * b);
}

void oac_velocities_from_angular_momenta(const double* axes, const double* angular, double* axesVelocity) {
    for (int b = 0; b < bodies.getNumBodies(); b++)
        velocitiesFromAngularMomenta(&bodies.inertia[3 * b], axes + 9 * b, angular + 3 * b, axesVelocity + 9 * b);
}

void oac_complete_axes(double* axes, double* axesVelocity) {
    for (int b = 0; b < bodies.getNumBodies(); b++)
        completeAxes(bodies.numAxes[b], axes + 9 * b, axesVelocity == nullptr ? nullptr : axesVelocity + 9 * b);
}

void oac_linear_frame(int n, double* axes) {
    for (int b = 0; b < n; b++)
        linearFrame(axes + 9 * b);
}

void oac_project_site_state(const double* positions, const double* velocities, double* centers, double* axes,
                            double* momenta, double* angular) {
    BodyState state;
    state.resize(bodies.getNumBodies());
    for (int b = 0; b < bodies.getNumBodies(); b++)
        projectSiteState(bodies, b, positions, velocities, nullptr, state);
    for (std::size_t j = 0; j < state.centers.size(); j++) {
        centers[j] = state.centers[j];
        momenta[j] = state.momenta[j];
        angular[j] = state.angular[j];
    }
    for (std::size_t j = 0; j < state.axes.size(); j++)
        axes[j] = state.axes[j];
}

double oac_kinetic_energy(const double* momenta, const double* angular) {
    double total = 0.0;
    for (int b = 0; b < bodies.getNumBodies(); b++)
        total += kineticEnergy(bodies.masses[b], &bodies.inertia[3 * b], momenta + 3 * b, angular + 3 * b);
    return total;
}

/**
 * Run `steps` steps from (centers, momenta, axes, angular) in place with the test force (CoreTestForces.h,
 * force = {tether k, pair amplitude A, pair width w}); scheme 0 NVE, 1 Langevin, 2 CSVR with
 * thermostat = {temperature, friction, rotational friction, relaxation time, degrees of freedom}; the draws
 * of step i have the counter firstStep + i. Returns 0, or -1 with oac_last_error().
 */
int oac_run(int scheme, int steps, double timestep, const double* force, const double* thermostat, std::uint64_t seed,
            std::uint64_t firstStep, double* centers, double* momenta, double* axes, double* angular,
            double* energies) {
    try {
        const int n = bodies.getNumBodies();
        BodyState state;
        state.resize(n);
        state.centers.assign(centers, centers + 3 * n);
        state.momenta.assign(momenta, momenta + 3 * n);
        state.axes.assign(axes, axes + 9 * n);
        state.angular.assign(angular, angular + 3 * n);
        TestForce testForce(bodies, force[0], force[1], force[2]);
        const SiteForceFunction siteForces = [&](const std::vector<double>& sites, std::vector<double>& forces) {
            testForce.forces(sites, forces);
        };
        computeGeneralizedForces(bodies, state, siteForces);
        for (int i = 0; i < steps; i++) {
            const std::uint64_t step = firstStep + static_cast<std::uint64_t>(i);
            if (scheme == 0)
                splittingStep(bodies, state, timestep, siteForces);
            else if (scheme == 1)
                langevinSplittingStep(bodies, state, timestep, thermostat[0], thermostat[1], thermostat[2], seed, step,
                                      siteForces);
            else if (scheme == 2)
                csvrSplittingStep(bodies, state, timestep, thermostat[0], thermostat[3],
                                  static_cast<int>(thermostat[4]), seed, step, siteForces);
            else
                throw std::invalid_argument("unknown scheme " + std::to_string(scheme) + "; use 0, 1 or 2");
            if (energies != nullptr) {
                std::vector<double> sites(3 * static_cast<std::size_t>(bodies.getNumSites()));
                for (int b = 0; b < n; b++)
                    splittingSites(bodies, state, b, sites.data(), nullptr);
                energies[2 * i] = testForce.energy(sites);
                energies[2 * i + 1] = kineticEnergy(bodies, state);
            }
        }
        for (int j = 0; j < 3 * n; j++) {
            centers[j] = state.centers[j];
            momenta[j] = state.momenta[j];
            angular[j] = state.angular[j];
        }
        for (int j = 0; j < 9 * n; j++)
            axes[j] = state.axes[j];
        return 0;
    }
    catch (const std::exception& error) {
        lastError = error.what();
        return -1;
    }
}

/**
 * The splitting scheme as the Python dynamics runs it (AxisDynamics(method="splitting")), from (R, R-dot, U,
 * U-dot) in place, returning (R, P, U, L): the linear frames rebuilt from u_1 at the start, L from u-dot
 * (angularMomentaFromVelocities), then per step rebuildLinearFrame, the NVE step, correctSplittingAxes and
 * P = (P / m) m (the dynamics stores R-dot).
 */
int oac_dynamics_splitting_run(int steps, double timestep, const double* force, double* centers, double* rates,
                               double* axes, double* axesVelocity, double* momenta, double* angular) {
    try {
        const int n = bodies.getNumBodies();
        BodyState state;
        state.resize(n);
        state.centers.assign(centers, centers + 3 * n);
        state.axes.assign(axes, axes + 9 * n);
        for (int b = 0; b < n; b++) {
            if (bodies.numAxes[b] == 1)
                linearFrame(&state.axes[9 * b]);
            for (int d = 0; d < 3; d++)
                state.momenta[3 * b + d] = rates[3 * b + d] * bodies.masses[b];
            angularMomentaFromVelocities(bodies.numAxes[b], &bodies.lambdas[3 * b], &state.axes[9 * b],
                                         axesVelocity + 9 * b, &state.angular[3 * b]);
        }
        TestForce testForce(bodies, force[0], force[1], force[2]);
        const SiteForceFunction siteForces = [&](const std::vector<double>& sites, std::vector<double>& forces) {
            testForce.forces(sites, forces);
        };
        computeGeneralizedForces(bodies, state, siteForces);
        for (int i = 0; i < steps; i++) {
            for (int b = 0; b < n; b++)
                rebuildLinearFrame(bodies, state, b);
            splittingStep(bodies, state, timestep, siteForces);
            for (int b = 0; b < n; b++) {
                correctSplittingAxes(bodies, state, b);
                for (int d = 0; d < 3; d++)
                    state.momenta[3 * b + d] = state.momenta[3 * b + d] / bodies.masses[b] * bodies.masses[b];
            }
        }
        for (int j = 0; j < 3 * n; j++) {
            centers[j] = state.centers[j];
            momenta[j] = state.momenta[j];
            angular[j] = state.angular[j];
        }
        for (int j = 0; j < 9 * n; j++)
            axes[j] = state.axes[j];
        return 0;
    }
    catch (const std::exception& error) {
        lastError = error.what();
        return -1;
    }
}

void oac_philox(const std::uint64_t* counter, const std::uint64_t* key, std::uint64_t* out) {
    philox4x64(counter, key, out);
}

void oac_body_normals(std::uint64_t seed, std::uint64_t step, int body, double* out) {
    bodyNormals(seed, step, body, out);
}

/** n draws of one step's stream: kind 0 raw words (as doubles' bits), 1 uniforms, 2 normals, 3 gamma(shape). */
void oac_stream(std::uint64_t seed, std::uint64_t step, std::uint64_t purpose, int kind, double shape, int n,
                double* out, std::uint64_t* words) {
    KineticStream stream(seed, step, purpose);
    for (int i = 0; i < n; i++) {
        if (kind == 0)
            words[i] = stream.nextWord();
        else if (kind == 1)
            out[i] = stream.nextUniform();
        else if (kind == 2)
            out[i] = stream.nextNormal();
        else
            out[i] = stream.nextGamma(shape);
    }
}

double oac_csvr_scale(double kinetic, double temperature, int dof, double duration, double tau, std::uint64_t seed,
                      std::uint64_t step) {
    return csvrScale(kinetic, temperature, dof, duration, tau, seed, step);
}

void oac_ornstein_uhlenbeck(double mass, const double* inertia, double duration, double temperature, double friction,
                            double rotationalFriction, const double* normals, double* momentum, double* angular) {
    ornsteinUhlenbeck(mass, inertia, duration, temperature, friction, rotationalFriction, normals, momentum, angular);
}

// ---- the paper scheme (states y in the per-body layout of PaperScheme.h) ---------------------------------

void oac_lagrangian_derivative(const double* y, const double* siteForces, double* out) {
    for (int b = 0; b < bodies.getNumBodies(); b++)
        lagrangianDerivative(bodies, b, y + PaperStateSize * b, siteForces, nullptr, out + PaperStateSize * b);
}

void oac_paper_sites(const double* y, double* sites) {
    for (int b = 0; b < bodies.getNumBodies(); b++)
        paperSites(bodies, b, y + PaperStateSize * b, sites, nullptr);
}

/** finishBody of every body; figures = {finite, moved, turned, before, after, finite out} (1/0 for flags). */
void oac_finish(const double* raw, const double* old, int correct, double* out, double* figures) {
    FinishFigures total;
    for (int b = 0; b < bodies.getNumBodies(); b++) {
        FinishFigures one;
        finishBody(bodies, b, raw + PaperStateSize * b, old + PaperStateSize * b, correct != 0,
                   out + PaperStateSize * b, one);
        combineFigures(total, one);
    }
    const double values[6] = {total.finite ? 1.0 : 0.0,   total.moved, total.turned, total.before, total.after,
                              total.finiteOut ? 1.0 : 0.0};
    for (int j = 0; j < 6; j++)
        figures[j] = values[j];
}

/** `steps` steps of the paper scheme from y (in place) with the test force; history out (96 per body). */
int oac_paper_run(int steps, double timestep, double startTimestep, int startSteps, int correct, const double* force,
                  double* y, double* history, double* deviations) {
    try {
        const int n = bodies.getNumBodies();
        TestForce testForce(bodies, force[0], force[1], force[2]);
        const SiteForceFunction siteForces = [&](const std::vector<double>& sites, std::vector<double>& forces) {
            testForce.forces(sites, forces);
        };
        PaperIntegrator integrator(bodies, timestep, startTimestep, startSteps, correct != 0);
        integrator.setState(std::vector<double>(y, y + PaperStateSize * n));
        for (int i = 0; i < steps; i++) {
            const FinishFigures figures = integrator.step(siteForces);
            if (deviations != nullptr) {
                deviations[2 * i] = figures.before;
                deviations[2 * i + 1] = figures.after;
            }
        }
        const std::vector<double>& state = integrator.getState();
        for (int j = 0; j < PaperStateSize * n; j++)
            y[j] = state[j];
        const std::vector<double>& rows = integrator.getHistory();
        for (int j = 0; j < GearHistorySize * n; j++)
            history[j] = rows[j];
        return 0;
    }
    catch (const std::exception& error) {
        lastError = error.what();
        return -1;
    }
}

} // extern "C"
