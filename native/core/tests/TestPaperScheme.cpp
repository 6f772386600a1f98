/*
 * Physics of the C++ paper scheme, independent of the Python code: the accelerations keep the constraints'
 * second derivative (3.12) and give dL/dt = torque, the scheme converges at high order and conserves energy,
 * and the section-4 correction leaves the axes orthonormal and their rates tangent to round-off.
 */

#include "PhysicsHelpers.h"
#include "omm_axes/PaperScheme.h"

using namespace OmmAxes;

namespace {

/** The Lagrangian state (24 per body) of a BodyState: R-dot = P / m, u_k-dot = omega x u_k. */
std::vector<double> lagrangianState(const BodyData& bodies, const BodyState& state) {
    const int n = bodies.getNumBodies();
    std::vector<double> y(PaperStateSize * static_cast<std::size_t>(n));
    for (int b = 0; b < n; b++) {
        double* block = &y[PaperStateSize * b];
        for (int d = 0; d < 3; d++) {
            block[d] = state.centers[3 * b + d];
            block[3 + d] = state.momenta[3 * b + d] / bodies.masses[b];
        }
        for (int j = 0; j < 9; j++)
            block[6 + j] = state.axes[9 * b + j];
        velocitiesFromAngularMomenta(&bodies.inertia[3 * b], &state.axes[9 * b], &state.angular[3 * b], block + 15);
    }
    return y;
}

double rowDot(const double* a, int i, const double* b, int j) {
    return a[3 * i] * b[3 * j] + a[3 * i + 1] * b[3 * j + 1] + a[3 * i + 2] * b[3 * j + 2];
}

void testAccelerationsKeepConstraintsAndTorque() {
    const BodyData bodies = mixedBodies();
    const TestForce force(bodies, 50.0, 20.0, 0.25);
    const BodyState state = randomState(bodies, 21, 1.0);
    const std::vector<double> y = lagrangianState(bodies, state);
    std::vector<double> sites(3 * static_cast<std::size_t>(bodies.getNumSites())), forces(sites.size());
    for (int b = 0; b < bodies.getNumBodies(); b++)
        paperSites(bodies, b, &y[PaperStateSize * b], sites.data(), nullptr);
    force.forces(sites, forces);
    double worstConstraint = 0.0, scaleConstraint = 0.0, worstTorque = 0.0, scaleTorque = 0.0;
    for (int b = 0; b < bodies.getNumBodies(); b++) {
        const int m = bodies.numAxes[b];
        double f[PaperStateSize];
        lagrangianDerivative(bodies, b, &y[PaperStateSize * b], forces.data(), nullptr, f);
        const double* u = &y[PaperStateSize * b + 6];
        const double* v = &y[PaperStateSize * b + 15];
        const double* a = f + 15;
        // (3.12): u_i-ddot.u_j + 2 u_i-dot.u_j-dot + u_i.u_j-ddot = 0 over dynamical pairs.
        for (int i = 0; i < m; i++)
            for (int j = 0; j < m; j++) {
                const double terms[3] = {rowDot(a, i, u, j), 2.0 * rowDot(v, i, v, j), rowDot(u, i, a, j)};
                worstConstraint = std::fmax(worstConstraint, std::fabs(terms[0] + terms[1] + terms[2]));
                for (double t : terms)
                    scaleConstraint = std::fmax(scaleConstraint, std::fabs(t));
            }
        if (m == 0)
            continue;
        // dL/dt = sum_k lambda_k u_k x u_k-ddot (the u_k-dot x u_k-dot terms vanish) = sum_k u_k x F_k.
        double center[3], axisForce[9], tau[3];
        generalizedForces(bodies, b, u, forces.data(), nullptr, center, axisForce);
        torques(u, axisForce, tau);
        for (int d = 0; d < 3; d++) {
            double rate = 0.0;
            for (int k = 0; k < m; k++) {
                const double* uk = u + 3 * k;
                const double* ak = a + 3 * k;
                const double c[3] = {uk[1] * ak[2] - uk[2] * ak[1], uk[2] * ak[0] - uk[0] * ak[2],
                                     uk[0] * ak[1] - uk[1] * ak[0]};
                rate += bodies.lambdas[3 * b + k] * c[d];
            }
            worstTorque = std::fmax(worstTorque, std::fabs(rate - tau[d]));
            scaleTorque = std::fmax(scaleTorque, std::fabs(tau[d]));
        }
    }
    check(worstConstraint < 1e-12 * scaleConstraint,
          "accelerations (3.11)-(3.14) keep the constraints' second derivative (3.12)", worstConstraint,
          1e-12 * scaleConstraint);
    check(worstTorque < 1e-12 * scaleTorque, "accelerations give dL/dt = sum_k u_k x F_k (all kinds)", worstTorque,
          1e-12 * scaleTorque);
}

std::vector<double> paperRun(const BodyData& bodies, const SiteForceFunction& forces, const std::vector<double>& y0,
                             double timestep, double startTimestep, int gearSteps, double& worstAfter,
                             double& worstTangent) {
    PaperIntegrator integrator(bodies, timestep, startTimestep);
    integrator.setState(y0);
    worstAfter = worstTangent = 0.0;
    for (int i = 0; i < 7 + gearSteps; i++) {
        const FinishFigures figures = integrator.step(forces);
        worstAfter = std::fmax(worstAfter, figures.after);
        const std::vector<double>& y = integrator.getState();
        for (int b = 0; b < bodies.getNumBodies(); b++) {
            const double* u = &y[PaperStateSize * b + 6];
            const double* v = &y[PaperStateSize * b + 15];
            for (int i = 0; i < bodies.numAxes[b]; i++)
                for (int j = 0; j < bodies.numAxes[b]; j++)
                    worstTangent = std::fmax(worstTangent, std::fabs(rowDot(u, i, v, j) + rowDot(u, j, v, i)));
        }
    }
    return integrator.getState();
}

double positionError(const BodyData& bodies, const std::vector<double>& a, const std::vector<double>& b) {
    double worst = 0.0;
    for (int body = 0; body < bodies.getNumBodies(); body++)
        for (int d = 0; d < 3; d++)
            worst = std::fmax(worst, std::fabs(a[PaperStateSize * body + d] - b[PaperStateSize * body + d]));
    return worst;
}

void testConvergenceAndCorrection() {
    const BodyData bodies = mixedBodies();
    const TestForce force(bodies, 50.0, 20.0, 0.25);
    const SiteForceFunction forces = [&force](const std::vector<double>& sites, std::vector<double>& out) {
        force.forces(sites, out);
    };
    const std::vector<double> y0 = lagrangianState(bodies, randomState(bodies, 23, 1.0));
    // Every run takes the same start (7 RK5 steps of h0 = 0.5 fs), then Gear's steps of h over 0.1 ps, so the
    // runs differ only in Gear's phase: its global error is O(h^7) (Gear's order 7, its history rescaled).
    const double h0 = 0.0005, duration = 0.1;
    double after = 0.0, tangent = 0.0, worstAfter = 0.0, worstTangent = 0.0;
    const std::vector<double> reference = paperRun(bodies, forces, y0, 0.00025, h0, 400, after, tangent);
    const double timesteps[3] = {0.004, 0.002, 0.001};
    double errors[3];
    for (int j = 0; j < 3; j++) {
        const int n = static_cast<int>(std::lround(duration / timesteps[j]));
        errors[j] = positionError(bodies, paperRun(bodies, forces, y0, timesteps[j], h0, n, after, tangent), reference);
        worstAfter = std::fmax(worstAfter, after);
        worstTangent = std::fmax(worstTangent, tangent);
        std::printf("     h = %g ps: largest centre error %.3e nm\n", timesteps[j], errors[j]);
    }
    for (int j = 0; j < 2; j++) {
        const double order = std::log2(errors[j] / errors[j + 1]);
        check(order > 6.0 && order < 8.0,
              "paper scheme: Gear's phase converges at order 7, h = " + std::to_string(timesteps[j]) + " / 2", order,
              6.0);
    }
    check(worstAfter <= RoundOffDeviation, "correction: axes orthonormal to round-off after every step", worstAfter,
          RoundOffDeviation);
    check(worstTangent < 1e-12, "correction: u_i.u_j-dot + u_j.u_i-dot = 0 after every step (1/ps)", worstTangent,
          1e-12);
}

void testEnergyConservation() {
    const BodyData bodies = mixedBodies();
    const TestForce force(bodies, 50.0, 20.0, 0.25);
    const SiteForceFunction forces = [&force](const std::vector<double>& sites, std::vector<double>& out) {
        force.forces(sites, out);
    };
    const BodyState start = randomState(bodies, 25, 1.0);
    PaperIntegrator integrator(bodies, 0.001, 0.00025);
    integrator.setState(lagrangianState(bodies, start));
    auto energy = [&]() {
        const std::vector<double>& y = integrator.getState();
        std::vector<double> sites(3 * static_cast<std::size_t>(bodies.getNumSites()));
        double kinetic = 0.0;
        for (int b = 0; b < bodies.getNumBodies(); b++) {
            paperSites(bodies, b, &y[PaperStateSize * b], sites.data(), nullptr);
            const double* v = &y[PaperStateSize * b + 3];
            kinetic += 0.5 * bodies.masses[b] * (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
            for (int k = 0; k < bodies.numAxes[b]; k++)
                kinetic += 0.5 * bodies.lambdas[3 * b + k] *
                           rowDot(&y[PaperStateSize * b + 15], k, &y[PaperStateSize * b + 15], k);
        }
        return kinetic + force.energy(sites);
    };
    const double energy0 = energy();
    double worst = 0.0;
    for (int i = 0; i < 2000; i++) {
        integrator.step(forces);
        worst = std::fmax(worst, std::fabs(energy() - energy0) / std::fabs(energy0));
    }
    // T = m |R-dot|^2 / 2 + sum_k lambda_k |u_k-dot|^2 / 2 (3.6): conserved to the scheme's accuracy.
    // These bodies spin at up to ~30 rad/ps; at 2 fs Gear's scheme is unstable on such fast rotors (the Python core's
    // too).
    check(worst < 1e-9, "paper scheme: relative energy error over 2000 steps of 1 fs (h0 = 0.25 fs)", worst, 1e-9);
}

} // namespace

int main() {
    testAccelerationsKeepConstraintsAndTorque();
    testConvergenceAndCorrection();
    testEnergyConservation();
    std::printf("%d failure(s)\n", failures);
    return failures == 0 ? 0 : 1;
}
