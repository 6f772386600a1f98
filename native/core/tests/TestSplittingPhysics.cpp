/*
 * Physics of the C++ splitting core, independent of the Python code: conservation laws of the exact
 * rotations, the analytic linear rotor, second-order convergence, time reversibility, the generalized
 * forces as derivatives of the potential, the projection of a rigid site state, and Philox's known answers.
 */

#include "PhysicsHelpers.h"
#include "omm_axes/BodyThermostats.h"

using namespace OmmAxes;

namespace {

void testFreeAsymmetricRotor() {
    BodyData bodies;
    addBody(bodies, {3.0, 3.0, 2.0, 2.0, 1.0, 1.0},
            {0.12, 0, 0, -0.12, 0, 0, 0, 0.09, 0, 0, -0.09, 0, 0, 0, 0.05, 0, 0, -0.05}, 3);
    bodies.finalize();
    const TestForce none(bodies, 0.0, 0.0, 1.0);
    const SiteForceFunction forces = testForces(none);
    double energyError[2];
    for (int refinement = 0; refinement < 2; refinement++) {
        BodyState state = randomState(bodies, 3, 1.0);
        // A tumbling rotor, far from a steady rotation about a principal axis.
        state.angular = {1.1, -0.9, 1.4};
        computeGeneralizedForces(bodies, state, forces);
        double space0[3], space[3];
        spaceAngularMomenta(&state.axes[0], &state.angular[0], space0);
        const double energy0 = kineticEnergy(bodies, state);
        const double timestep = 0.002 / (1 << refinement);
        const int steps = 2000 << refinement;
        double worstSpace = 0.0, worstFrame = 0.0, worstEnergy = 0.0, worstBodyNorm = 0.0;
        const double norm0 = std::sqrt(state.angular[0] * state.angular[0] + state.angular[1] * state.angular[1] +
                                       state.angular[2] * state.angular[2]);
        double frame200 = 0.0;
        for (int i = 0; i < steps; i++) {
            splittingStep(bodies, state, timestep, forces);
            if (i == 199)
                frame200 = std::fmax(worstFrame, orthonormality(&state.axes[0]));
            spaceAngularMomenta(&state.axes[0], &state.angular[0], space);
            for (int d = 0; d < 3; d++)
                worstSpace = std::fmax(worstSpace, std::fabs(space[d] - space0[d]) / norm0);
            worstFrame = std::fmax(worstFrame, orthonormality(&state.axes[0]));
            worstEnergy = std::fmax(worstEnergy, std::fabs(kineticEnergy(bodies, state) - energy0) / energy0);
            const double norm = std::sqrt(state.angular[0] * state.angular[0] + state.angular[1] * state.angular[1] +
                                          state.angular[2] * state.angular[2]);
            worstBodyNorm = std::fmax(worstBodyNorm, std::fabs(norm - norm0) / norm0);
        }
        const std::string at = " (h = " + std::to_string(timestep) + " ps, " + std::to_string(steps) + " steps)";
        check(worstSpace < 1e-13, "free rotor: space angular momentum conserved to round-off" + at, worstSpace, 1e-13);
        check(worstBodyNorm < 1e-13, "free rotor: |L| in the body frame conserved to round-off" + at, worstBodyNorm,
              1e-13);
        // Round-off in the frame walks randomly, as the square root of the number of rotations: 1e-14 after
        // 200 steps (1000 exact rotations), sqrt(steps / 200) times that after more.
        const double frameBound = 1e-14 * std::sqrt(steps / 200.0);
        check(frame200 < 1e-14, "free rotor: axes orthonormal after 200 steps", frame200, 1e-14);
        check(worstFrame < frameBound, "free rotor: axes orthonormal" + at, worstFrame, frameBound);
        energyError[refinement] = worstEnergy;
    }
    // The composition of exact rotations about different axes is a second-order splitting of the
    // asymmetric rotor: its energy error is bounded and shrinks fourfold when h is halved.
    const double order = std::log2(energyError[0] / energyError[1]);
    check(std::fabs(order - 2.0) < 0.1, "free rotor: energy error of order h^2 (observed order)", order, 2.1);
    check(energyError[0] < 1e-3, "free rotor: energy error bounded at h = 2 fs", energyError[0], 1e-3);
}

void testLinearRotorIsExact() {
    BodyData bodies;
    addBody(bodies, {12.0, 16.0}, {0.064, 0, 0, -0.048, 0, 0}, 1);
    bodies.finalize();
    BodyState state = randomState(bodies, 5, 1.0);
    state.angular = {0.0, 0.7, -1.3};
    double space[3], axis0[3];
    spaceAngularMomenta(&state.axes[0], &state.angular[0], space);
    for (int d = 0; d < 3; d++)
        axis0[d] = state.axes[d];
    const double size = std::sqrt(space[0] * space[0] + space[1] * space[1] + space[2] * space[2]);
    const double n[3] = {space[0] / size, space[1] / size, space[2] / size};
    const double rate = size / bodies.lambdas[0];
    double worst = 0.0;
    double t = 0.0;
    for (int i = 0; i < 5000; i++) {
        rotorFlow(1, &bodies.inertia[0], &bodies.lambdas[0], 0.002, &state.axes[0], &state.angular[0]);
        t += 0.002;
        double expected[3];
        rotate(n, rate * t, axis0, expected);
        for (int d = 0; d < 3; d++)
            worst = std::fmax(worst, std::fabs(state.axes[d] - expected[d]));
    }
    check(worst < 1e-11, "linear rotor: u_1(t) is the analytic rotation about L (5000 steps)", worst, 1e-11);
}

void testSecondOrderConvergence() {
    const BodyData bodies = mixedBodies();
    const TestForce force(bodies, 50.0, 20.0, 0.25);
    const SiteForceFunction forces = testForces(force);
    const double duration = 0.2;
    auto run = [&](int steps) {
        BodyState state = randomState(bodies, 7, 1.0);
        computeGeneralizedForces(bodies, state, forces);
        for (int i = 0; i < steps; i++)
            splittingStep(bodies, state, duration / steps, forces);
        return sitesOf(bodies, state);
    };
    const std::vector<double> reference = run(3200);
    double errors[3];
    for (int j = 0; j < 3; j++)
        errors[j] = maxDifference(run(50 << j), reference);
    for (int j = 0; j < 2; j++) {
        const double order = std::log2(errors[j] / errors[j + 1]);
        check(std::fabs(order - 2.0) < 0.15,
              "splitting: site positions converge at second order, h = " + std::to_string(duration / (50 << j)), order,
              2.15);
    }
}

void testReversibility() {
    const BodyData bodies = mixedBodies();
    const TestForce force(bodies, 50.0, 20.0, 0.25);
    const SiteForceFunction forces = testForces(force);
    BodyState state = randomState(bodies, 9, 1.0);
    computeGeneralizedForces(bodies, state, forces);
    const BodyState start = state;
    for (int i = 0; i < 500; i++)
        splittingStep(bodies, state, 0.002, forces);
    const double moved = maxDifference(state.centers, start.centers);
    for (double& p : state.momenta)
        p = -p;
    for (double& l : state.angular)
        l = -l;
    for (int i = 0; i < 500; i++)
        splittingStep(bodies, state, 0.002, forces);
    for (double& p : state.momenta)
        p = -p;
    for (double& l : state.angular)
        l = -l;
    const double back = std::fmax(maxDifference(state.centers, start.centers), maxDifference(state.axes, start.axes));
    check(moved > 0.05, "reversibility: the bodies moved (nm)", moved, 0.05);
    check(back < 1e-11, "reversibility: 500 steps, momenta flipped, 500 steps back (nm)", back, 1e-11);
    const double momenta =
        std::fmax(maxDifference(state.momenta, start.momenta), maxDifference(state.angular, start.angular));
    check(momenta < 1e-9, "reversibility: momenta and angular momenta recovered", momenta, 1e-9);
}

void testEnergyConservation() {
    const BodyData bodies = mixedBodies();
    const TestForce force(bodies, 50.0, 20.0, 0.25);
    const SiteForceFunction forces = testForces(force);
    BodyState state = randomState(bodies, 11, 1.0);
    computeGeneralizedForces(bodies, state, forces);
    auto total = [&]() {
        return force.energy(sitesOf(bodies, state)) + kineticEnergy(bodies, state);
    };
    const double energy0 = total();
    double first = 0.0, last = 0.0;
    for (int i = 0; i < 20000; i++) {
        splittingStep(bodies, state, 0.001, forces);
        const double error = std::fabs(total() - energy0) / std::fabs(energy0);
        if (i < 10000)
            first = std::fmax(first, error);
        else
            last = std::fmax(last, error);
    }
    // A symplectic scheme: the energy error stays bounded, no drift between the two halves of the run.
    check(first < 1e-4, "NVE: relative energy error bounded (first 10000 steps)", first, 1e-4);
    check(last < 2.0 * first, "NVE: no drift (second half against twice the first)", last, 2.0 * first);
}

void testGeneralizedForcesAreDerivatives() {
    const BodyData bodies = mixedBodies();
    const TestForce force(bodies, 50.0, 20.0, 0.25);
    BodyState state = randomState(bodies, 13, 1.0);
    const std::vector<double> sites = sitesOf(bodies, state);
    std::vector<double> siteForces(sites.size());
    force.forces(sites, siteForces);
    for (int b = 0; b < bodies.getNumBodies(); b++)
        splittingForces(bodies, state, b, siteForces.data(), nullptr);
    const double epsilon = 1e-5;
    double worst = 0.0, scale = 0.0;
    for (int b = 0; b < bodies.getNumBodies(); b++) {
        double tau[3];
        torques(&state.axes[9 * b], &state.axisForces[9 * b], tau);
        for (int e = 0; e < 3; e++) {
            // F_R.e = -dV/dR.e and tau.e = -d/dphi V(rotation of U about e by phi), central differences.
            double difference[2];
            double rotational[2];
            for (int sign = 0; sign < 2; sign++) {
                const double step = sign == 0 ? epsilon : -epsilon;
                BodyState moved = state;
                moved.centers[3 * b + e] += step;
                difference[sign] = force.energy(sitesOf(bodies, moved));
                BodyState turned = state;
                double unit[3] = {0.0, 0.0, 0.0};
                unit[e] = 1.0;
                for (int k = 0; k < 3; k++)
                    rotate(unit, step, &state.axes[9 * b + 3 * k], &turned.axes[9 * b + 3 * k]);
                rotational[sign] = force.energy(sitesOf(bodies, turned));
            }
            const double centerDerivative = -(difference[0] - difference[1]) / (2 * epsilon);
            const double torqueDerivative = -(rotational[0] - rotational[1]) / (2 * epsilon);
            worst = std::fmax(worst, std::fabs(centerDerivative - state.centerForces[3 * b + e]));
            if (bodies.numAxes[b] > 0)
                worst = std::fmax(worst, std::fabs(torqueDerivative - tau[e]));
            scale = std::fmax(scale, std::fabs(state.centerForces[3 * b + e]));
        }
    }
    // The central differences err by epsilon^2 V'''/6 ~ 1e-10 A / w^3, 1e-7 here, far below any wrong term.
    check(worst < 1e-8 * scale, "generalized forces and torques are -dV/dR and -dV/dphi (all kinds)", worst,
          1e-8 * scale);
}

void testProjection() {
    const BodyData bodies = mixedBodies();
    const BodyState state = randomState(bodies, 15, 1.0);
    const std::vector<double> sites = sitesOf(bodies, state);
    std::vector<double> velocities(sites.size());
    for (int b = 0; b < bodies.getNumBodies(); b++)
        splittingSiteVelocities(bodies, state, b, velocities.data(), nullptr);
    BodyState projected;
    projected.resize(bodies.getNumBodies());
    for (int b = 0; b < bodies.getNumBodies(); b++)
        projectSiteState(bodies, b, sites.data(), velocities.data(), nullptr, projected);
    const double positions =
        std::fmax(maxDifference(projected.centers, state.centers), maxDifference(projected.axes, state.axes));
    const double momenta =
        std::fmax(maxDifference(projected.momenta, state.momenta), maxDifference(projected.angular, state.angular));
    check(positions < 1e-13, "projection: a rigid site state gives back R and U", positions, 1e-13);
    check(momenta < 1e-11, "projection: ... and P and L", momenta, 1e-11);
}

void testDivergenceChecks() {
    const BodyData bodies = mixedBodies();
    const TestForce force(bodies, 50.0, 20.0, 0.25);
    const SiteForceFunction forces = testForces(force);
    BodyState state = randomState(bodies, 17, 1.0);
    computeGeneralizedForces(bodies, state, forces);
    auto figuresOf = [&](double timestep) {
        BodyState next = state;
        splittingStep(bodies, next, timestep, forces);
        FinishFigures total;
        for (int b = 0; b < bodies.getNumBodies(); b++)
            combineFigures(total, splittingFigures(bodies, state, next, b));
        return total;
    };
    const FinishFigures normal = figuresOf(0.002);
    check(!diverged(normal), "divergence: a 2 fs step passes (largest site move, nm)", normal.moved + normal.turned,
          MaxStepDisplacement);
    const FinishFigures large = figuresOf(0.2);
    check(diverged(large), "divergence: a 200 fs step is caught (largest site move, nm)", large.moved + large.turned,
          MaxStepDisplacement);
    state.momenta[0] = std::nan("");
    const FinishFigures broken = figuresOf(0.002);
    check(diverged(broken) && !broken.finite, "divergence: a NaN is caught", broken.finite ? 1.0 : 0.0, 0.0);
}

void testPhiloxKnownAnswers() {
    // Random123's kat_vectors for philox4x64 with 10 rounds.
    const std::uint64_t counters[3][4] = {
        {0, 0, 0, 0},
        {~0ULL, ~0ULL, ~0ULL, ~0ULL},
        {0x243f6a8885a308d3ULL, 0x13198a2e03707344ULL, 0xa4093822299f31d0ULL, 0x082efa98ec4e6c89ULL}};
    const std::uint64_t keys[3][2] = {{0, 0}, {~0ULL, ~0ULL}, {0x452821e638d01377ULL, 0xbe5466cf34e90c6cULL}};
    const std::uint64_t expected[3][4] = {
        {0x16554d9eca36314cULL, 0xdb20fe9d672d0fdcULL, 0xd7e772cee186176bULL, 0x7e68b68aec7ba23bULL},
        {0x87b092c3013fe90bULL, 0x438c3c67be8d0224ULL, 0x9cc7d7c69cd777b6ULL, 0xa09caebf594f0ba0ULL},
        {0xa528f45403e61d95ULL, 0x38c72dbd566e9788ULL, 0xa5a1610e72fd18b5ULL, 0x57bd43b5e52b7fe6ULL}};
    int wrong = 0;
    for (int v = 0; v < 3; v++) {
        std::uint64_t out[4];
        philox4x64(counters[v], keys[v], out);
        for (int i = 0; i < 4; i++)
            wrong += out[i] != expected[v][i];
    }
    check(wrong == 0, "Philox4x64-10: Random123's known answers (wrong words)", wrong, 0);
}

} // namespace

int main() {
    testFreeAsymmetricRotor();
    testLinearRotorIsExact();
    testSecondOrderConvergence();
    testReversibility();
    testEnergyConservation();
    testGeneralizedForcesAreDerivatives();
    testProjection();
    testDivergenceChecks();
    testPhiloxKnownAnswers();
    std::printf("%d failure(s)\n", failures);
    return failures == 0 ? 0 : 1;
}
