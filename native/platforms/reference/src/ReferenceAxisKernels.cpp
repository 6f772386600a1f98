#include "ReferenceAxisKernels.h"
#include "omm_axes/BodySteps.h"
#include "omm_axes/BodyThermostats.h"
#include "openmm/AndersenThermostat.h"
#include "openmm/CMMotionRemover.h"
#include "openmm/MonteCarloAnisotropicBarostat.h"
#include "openmm/MonteCarloBarostat.h"
#include "openmm/MonteCarloFlexibleBarostat.h"
#include "openmm/MonteCarloMembraneBarostat.h"
#include "openmm/OpenMMException.h"
#include "openmm/internal/ContextImpl.h"
#include "openmm/reference/ReferencePlatform.h"
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <istream>
#include <ostream>

using namespace OpenMM;

namespace OmmAxes {

namespace {

// MaxStepDisplacement and MaxDeviationBeforeCorrection (native/core/BodySteps.h): the Python dynamics' rules.
/** Sites of a body displaced alike to within this (nm) were moved rigidly by translation (a barostat). */
constexpr double TranslationTolerance = 1e-12;

ReferencePlatform::PlatformData& platformData(ContextImpl& context) {
    return *reinterpret_cast<ReferencePlatform::PlatformData*>(context.getPlatformData());
}

/** The x, y, z of every particle as one array (Vec3 is three contiguous doubles, as OpenMM's kernels use it). */
double* flat(std::vector<Vec3>& vectors) {
    return vectors.empty() ? nullptr : &vectors[0][0];
}

bool finite(const std::vector<double>& values, int first, int last) {
    for (int i = first; i < last; i++)
        if (!std::isfinite(values[i]))
            return false;
    return true;
}

template <typename T>
void writeVector(std::ostream& stream, const std::vector<T>& values) {
    std::uint64_t size = values.size();
    stream.write(reinterpret_cast<const char*>(&size), sizeof(size));
    if (size > 0)
        stream.write(reinterpret_cast<const char*>(values.data()), sizeof(T) * size);
}

template <typename T>
void readVector(std::istream& stream, std::vector<T>& values, std::size_t expected) {
    std::uint64_t size = 0;
    stream.read(reinterpret_cast<char*>(&size), sizeof(size));
    if (!stream || size != expected)
        throw OpenMMException("AxisIntegrator: the checkpoint's body state does not fit these bodies; load it into "
                              "a Context of the System that saved it");
    values.resize(size);
    if (size > 0)
        stream.read(reinterpret_cast<char*>(values.data()), sizeof(T) * size);
}

} // namespace

void ReferenceIntegrateAxisStepKernel::initialize(const System& system, const AxisIntegrator& integrator) {
    // These Forces move particles or change velocities in updateContextState without telling the
    // integrator; with any of them the Context is compared with what was written at every step.
    watch = false;
    for (int i = 0; i < system.getNumForces(); i++) {
        const Force& force = system.getForce(i);
        if (dynamic_cast<const CMMotionRemover*>(&force) || dynamic_cast<const AndersenThermostat*>(&force) ||
            dynamic_cast<const MonteCarloBarostat*>(&force) ||
            dynamic_cast<const MonteCarloAnisotropicBarostat*>(&force) ||
            dynamic_cast<const MonteCarloMembraneBarostat*>(&force) ||
            dynamic_cast<const MonteCarloFlexibleBarostat*>(&force))
            watch = true;
    }
    virtualSites.clear();
    for (int i = 0; i < system.getNumParticles(); i++)
        if (system.isVirtualSite(i))
            virtualSites.push_back(i);
    takeUpBodies(integrator);
}

void ReferenceIntegrateAxisStepKernel::forEachBody(ContextImpl& context, const std::function<void(int, int)>& task) {
    ThreadPool& threads = platformData(context).threads;
    const int n = bodies.getNumBodies();
    const int numThreads = std::max(1, std::min(threads.getNumThreads(), n / 64));
    if (numThreads == 1) {
        task(0, n);
        return;
    }
    threads.execute([&](ThreadPool&, int thread) {
        if (thread < numThreads)
            task(static_cast<int>((static_cast<long long>(n) * thread) / numThreads),
                 static_cast<int>((static_cast<long long>(n) * (thread + 1)) / numThreads));
    });
    threads.waitForThreads();
}

void ReferenceIntegrateAxisStepKernel::takeUpBodies(const AxisIntegrator& integrator) {
    if (integrator.getBodyVersion() == bodyVersion)
        return;
    bodies = integrator.getBodyData();
    bodyVersion = integrator.getBodyVersion();
    state.resize(bodies.getNumBodies());
    previous = state;
    bodyFlags.assign(bodies.getNumBodies(), 0);
    bodyValues.assign(bodies.getNumBodies(), 0.0);
    bodyDeviations.assign(bodies.getNumBodies(), 0.0);
    maxDeviation = 0.0;
    valid = false;
    trustContext = false;
    paper.reset();
}

void ReferenceIntegrateAxisStepKernel::writePositions(ContextImpl& context) {
    double* positions = flat(*platformData(context).positions);
    const int* index = bodies.siteParticles.data();
    forEachBody(context, [&](int first, int last) {
        for (int b = first; b < last; b++)
            splittingSites(bodies, state, b, positions, index);
    });
    context.computeVirtualSites();
}

void ReferenceIntegrateAxisStepKernel::writeVelocities(ContextImpl& context) {
    double* velocities = flat(*platformData(context).velocities);
    const int* index = bodies.siteParticles.data();
    forEachBody(context, [&](int first, int last) {
        for (int b = first; b < last; b++)
            reportedSiteVelocities(b, velocities, index);
    });
}

void ReferenceIntegrateAxisStepKernel::reportedSiteVelocities(int b, double* velocities, const int* index) const {
    if (reportHalf == 0.0) {
        splittingSiteVelocities(bodies, state, b, velocities, index);
        return;
    }
    double momentum[3], angular[3];
    halfStepMomenta(bodies, state, b, reportHalf, momentum, angular);
    momentumSiteVelocities(bodies, state, b, momentum, angular, velocities, index);
}

void ReferenceIntegrateAxisStepKernel::computeForces(ContextImpl& context, const AxisIntegrator& integrator) {
    context.calcForcesAndEnergy(true, false, integrator.getIntegrationForceGroups());
    std::vector<Vec3>& siteForces = *platformData(context).forces;
    // OpenMM adds a virtual site's force to its parents and still leaves it in the site's row: the body
    // must count it once, through the parents.
    for (int site : virtualSites)
        siteForces[site] = Vec3();
    const double* forces = flat(siteForces);
    const int* index = bodies.siteParticles.data();
    forEachBody(context, [&](int first, int last) {
        for (int b = first; b < last; b++)
            splittingForces(bodies, state, b, forces, index);
    });
}

void ReferenceIntegrateAxisStepKernel::remember(ContextImpl& context) {
    if (!watch)
        return;  // changes from outside are announced by contextChanged()
    ReferencePlatform::PlatformData& data = platformData(context);
    writtenPositions = *data.positions;
    writtenVelocities = *data.velocities;
}

void ReferenceIntegrateAxisStepKernel::project(ContextImpl& context, const AxisIntegrator& integrator) {
    if (integrator.getApplyConstraints() && context.getSystem().getNumConstraints() > 0) {
        context.applyConstraints(integrator.getConstraintTolerance());
        context.applyVelocityConstraints(integrator.getConstraintTolerance());
    }
    ReferencePlatform::PlatformData& data = platformData(context);
    const double* positions = flat(*data.positions);
    const double* velocities = flat(*data.velocities);
    const int* index = bodies.siteParticles.data();
    forEachBody(context, [&](int first, int last) {
        for (int b = first; b < last; b++)
            projectSiteState(bodies, b, positions, velocities, index, state);
    });
    // The Context shows the rigid state at once, as the Python backend writes it.
    writePositions(context);
    computeForces(context, integrator);
    if (reportHalf != 0.0)
        // Velocities handed in are half-step ones, as reported: the boundary's P = P' + (h/2) F_R,
        // L_k = L'_k + (h/2) u_k.tau at these positions (take_half_step_velocities).
        forEachBody(context, [&](int first, int last) {
            for (int b = first; b < last; b++)
                splittingKick(bodies, state, b, reportHalf);
        });
    writeVelocities(context);
    remember(context);
    valid = true;
    trustContext = false;
    changed = false;
    moved = true;
    maxDeviation = 0.0;  // a new start, as the Python backend's diagnostics restart
}

void ReferenceIntegrateAxisStepKernel::synchronize(ContextImpl& context, const AxisIntegrator& integrator) {
    takeUpBodies(integrator);
    reportHalf = integrator.getThermostat() == AxisThermostat::None ? 0.0 : 0.5 * integrator.getStepSize();
    if (!valid || (changed && !trustContext)) {
        // A new start (setPositions, setState, a minimization): made rigid by projection.
        project(context, integrator);
        return;
    }
    ReferencePlatform::PlatformData& data = platformData(context);
    if (trustContext) {
        // After a checkpoint: the Context held the body state's sites and reported velocities, but a Force may
        // have changed them since (updateContextState runs before this step's synchronize): compare with
        // what this state writes, so that a CMMotionRemover or barostat acts as in the uninterrupted run.
        trustContext = false;
        changed = false;
        if (!watch)
            return;
        writtenPositions = *data.positions;
        writtenVelocities = *data.velocities;
        double* sites = flat(writtenPositions);
        double* siteVelocities = flat(writtenVelocities);
        const int* index = bodies.siteParticles.data();
        forEachBody(context, [&](int first, int last) {
            for (int b = first; b < last; b++) {
                splittingSites(bodies, state, b, sites, index);
                reportedSiteVelocities(b, siteVelocities, index);
            }
        });
    }
    if (!watch)
        return;
    const std::vector<Vec3>& positions = *data.positions;
    const std::vector<Vec3>& velocities = *data.velocities;
    if (positions.size() != writtenPositions.size()) {
        project(context, integrator);
        return;
    }
    const std::size_t bytes = sizeof(Vec3) * positions.size();
    if (std::memcmp(positions.data(), writtenPositions.data(), bytes) == 0 &&
        std::memcmp(velocities.data(), writtenVelocities.data(), bytes) == 0)
        return;
    // Per body: 0 unchanged, bit 1 translated, bit 2 velocities shifted alike, bit 4 anything else.
    // What OpenMM's between-step Forces do to rigid molecules is a translation (MonteCarloBarostat scales
    // molecule centres) or one shift of all velocities (CMMotionRemover): taken into R and P exactly.
    forEachBody(context, [&](int first, int last) {
        for (int b = first; b < last; b++) {
            char flags = 0;
            double mass = 0.0, shift[3] = {0, 0, 0}, boost[3] = {0, 0, 0};
            const int start = bodies.siteStart[b], stop = bodies.siteStart[b + 1];
            int reference = -1;
            for (int s = start; s < stop; s++)
                if (bodies.siteMasses[s] > 0) {
                    reference = bodies.siteParticles[s];
                    break;
                }
            if (reference < 0)
                continue;
            const Vec3 move = positions[reference] - writtenPositions[reference];
            const Vec3 kick = velocities[reference] - writtenVelocities[reference];
            for (int s = start; s < stop; s++) {
                const double m = bodies.siteMasses[s];
                if (m == 0)
                    continue;
                const int p = bodies.siteParticles[s];
                const Vec3 dr = positions[p] - writtenPositions[p];
                const Vec3 dv = velocities[p] - writtenVelocities[p];
                if (dr[0] != 0 || dr[1] != 0 || dr[2] != 0)
                    flags |= 1;
                if (dv[0] != 0 || dv[1] != 0 || dv[2] != 0)
                    flags |= 2;
                const Vec3 offR = dr - move, offV = dv - kick;
                if (std::sqrt(offR.dot(offR)) > TranslationTolerance || std::sqrt(offV.dot(offV)) > TranslationTolerance)
                    flags |= 4;
                mass += m;
                for (int d = 0; d < 3; d++) {
                    shift[d] += m * dr[d];
                    boost[d] += m * dv[d];
                }
            }
            if (flags != 0 && !(flags & 4)) {
                for (int d = 0; d < 3; d++) {
                    if (flags & 1)
                        state.centers[3 * b + d] += shift[d] / mass;
                    if (flags & 2)
                        state.momenta[3 * b + d] += bodies.masses[b] * (boost[d] / mass);
                }
            }
            bodyFlags[b] = flags;
        }
    });
    char all = 0;
    for (char flags : bodyFlags)
        all |= flags;
    if (all & 4) {
        // Moved otherwise (setPositions, setState, a minimization): a new start, made rigid.
        project(context, integrator);
        return;
    }
    if (all & 1) {
        writePositions(context);
        computeForces(context, integrator);
    }
    if (all != 0) {
        writeVelocities(context);
        remember(context);
        moved = true;
    }
}

void ReferenceIntegrateAxisStepKernel::diverged(ContextImpl& context, const AxisIntegrator& integrator,
                                                const std::string& detail) {
    state = previous;
    writePositions(context);
    writeVelocities(context);
    remember(context);
    ReferencePlatform::PlatformData& data = platformData(context);
    char line[768];
    std::snprintf(line, sizeof(line),
                  "%s: the integration diverged in step %lld (t = %.6g ps, h = %.4g fs): %s; the Context holds the "
                  "state before it; the start overlaps (minimize the energy first) or the step is too large for this "
                  "scheme (README, table 'Largest stable steps')",
                  integrator.getThermostat() == AxisThermostat::None ? "AxisIntegrator" : "AxisIntegrator (thermostatted)",
                  data.stepCount + 1, data.time, integrator.getStepSize() * 1e3, detail.c_str());
    throw OpenMMException(line);
}

void ReferenceIntegrateAxisStepKernel::keepBody(int b) {
    // The state before the step, body by body (undone from it if the step fails).
    std::copy_n(&state.centers[3 * b], 3, &previous.centers[3 * b]);
    std::copy_n(&state.momenta[3 * b], 3, &previous.momenta[3 * b]);
    std::copy_n(&state.axes[9 * b], 9, &previous.axes[9 * b]);
    std::copy_n(&state.angular[3 * b], 3, &previous.angular[3 * b]);
    std::copy_n(&state.centerForces[3 * b], 3, &previous.centerForces[3 * b]);
    std::copy_n(&state.axisForces[9 * b], 9, &previous.axisForces[9 * b]);
}

void ReferenceIntegrateAxisStepKernel::firstHalf(int b, double half, double flow) {
    keepBody(b);
    // A linear body's frame from u_1 alone, as the Python scheme starts each step: the body components of
    // L (and the thermostat's draws for them) do not depend on the completion axes it happens to carry.
    rebuildLinearFrame(bodies, state, b);
    splittingKick(bodies, state, b, half);
    splittingFreeFlow(bodies, state, b, flow);
}

void ReferenceIntegrateAxisStepKernel::checkAndPlace(int b, double* positions) {
    // Divergence: a non-finite state, a site moved further than MaxStepDisplacement, axes far from orthonormal.
    double moved = 0.0, change = 0.0;
    for (int d = 0; d < 3; d++)
        moved = std::fmax(moved, std::fabs(state.centers[3 * b + d] - previous.centers[3 * b + d]));
    for (int k = 0; k < bodies.numAxes[b]; k++)
        for (int d = 0; d < 3; d++) {
            const double delta = state.axes[9 * b + 3 * k + d] - previous.axes[9 * b + 3 * k + d];
            change += delta * delta;
        }
    moved += bodies.radii[b] * std::sqrt(change);
    const bool ok = finite(state.centers, 3 * b, 3 * b + 3) && finite(state.axes, 9 * b, 9 * b + 9) &&
                    finite(state.momenta, 3 * b, 3 * b + 3) && finite(state.angular, 3 * b, 3 * b + 3);
    bodyValues[b] = ok ? moved : INFINITY;
    bodyDeviations[b] = deviation(b);
    splittingSites(bodies, state, b, positions, bodies.siteParticles.data());
}

void ReferenceIntegrateAxisStepKernel::startPaper(const AxisIntegrator& integrator) {
    const double h = integrator.getStepSize();
    paper = std::make_unique<PaperStepper>(bodies, h, h / integrator.getStartSubsteps(),
                                           integrator.getStartSubsteps() * integrator.getStartIntervals());
    paperTimestep = h;
    const int n = bodies.getNumBodies();
    std::vector<double> y(PaperStateSize * static_cast<std::size_t>(n));
    for (int b = 0; b < n; b++) {
        double* block = &y[PaperStateSize * b];
        for (int d = 0; d < 3; d++) {
            block[d] = state.centers[3 * b + d];
            block[3 + d] = state.momenta[3 * b + d] / bodies.masses[b];
        }
        std::copy_n(&state.axes[9 * b], 9, block + 6);
        velocitiesFromAngularMomenta(&bodies.inertia[3 * b], &state.axes[9 * b], &state.angular[3 * b], block + 15);
    }
    paper->setState(y);
    moved = false;
}

void ReferenceIntegrateAxisStepKernel::takeUpPaperState(ContextImpl& context) {
    ReferencePlatform::PlatformData& data = platformData(context);
    double* positions = flat(*data.positions);
    double* velocities = flat(*data.velocities);
    const int* index = bodies.siteParticles.data();
    const std::vector<double>& y = paper->getState();
    forEachBody(context, [&](int first, int last) {
        for (int b = first; b < last; b++) {
            const double* block = &y[PaperStateSize * b];
            for (int d = 0; d < 3; d++) {
                state.centers[3 * b + d] = block[d];
                state.momenta[3 * b + d] = bodies.masses[b] * block[3 + d];
            }
            std::copy_n(block + 6, 9, &state.axes[9 * b]);
            angularMomentaFromVelocities(bodies.numAxes[b], &bodies.lambdas[3 * b], block + 6, block + 15,
                                         &state.angular[3 * b]);
            paperSites(bodies, b, block, positions, index);
            siteVelocities(bodies, b, block + 3, block + 15, velocities, index);
        }
    });
    context.computeVirtualSites();
}

void ReferenceIntegrateAxisStepKernel::executePaper(ContextImpl& context, const AxisIntegrator& integrator) {
    synchronize(context, integrator);
    ReferencePlatform::PlatformData& data = platformData(context);
    const double h = integrator.getStepSize();
    if (!paper || moved || h != paperTimestep)
        startPaper(integrator);  // a new state, or setStepSize(): the scheme starts again, as in Python
    const int groups = integrator.getIntegrationForceGroups();
    PaperStepper::ForceEvaluation forces = [&]() -> const double* {
        context.computeVirtualSites();
        context.calcForcesAndEnergy(true, false, groups);
        std::vector<Vec3>& all = *data.forces;
        for (int site : virtualSites)
            all[site] = Vec3();
        return flat(all);
    };
    PaperStepper::BodyLoop loop = [&](const std::function<void(int, int)>& task) { forEachBody(context, task); };
    previous = state;
    const int substeps = std::max(1, static_cast<int>(std::lround(h / paper->getNextTimestep())));
    for (int i = 0; i < substeps; i++) {
        const FinishFigures figures = paper->step(loop, flat(*data.positions), forces);
        if (OmmAxes::diverged(figures)) {
            // The stepper kept its state; the Context gets the body state of the step's start back.
            char detail[160];
            if (!figures.finite || !figures.finiteOut)
                std::snprintf(detail, sizeof(detail), "the state became non-finite");
            else if (figures.before > MaxDeviationBeforeCorrection)
                std::snprintf(detail, sizeof(detail),
                              "the axes came out %.2g from orthonormal (max |u_i.u_j - delta_ij|)", figures.before);
            else
                std::snprintf(detail, sizeof(detail), "a site moved up to %.3g nm in one step",
                              figures.moved + figures.turned);
            if (i > 0)
                startPaper(integrator);  // part of an OpenMM step was taken: begin again from its start
            diverged(context, integrator, detail);
        }
        maxDeviation = std::fmax(maxDeviation, figures.after);
    }
    takeUpPaperState(context);
    remember(context);
    data.time += h;
    data.stepCount++;
}

void ReferenceIntegrateAxisStepKernel::execute(ContextImpl& context, const AxisIntegrator& integrator) {
    if (integrator.getMethod() == "paper") {
        executePaper(context, integrator);
        return;
    }
    synchronize(context, integrator);
    ReferencePlatform::PlatformData& data = platformData(context);
    const double h = integrator.getStepSize();
    const double half = 0.5 * h;
    const AxisThermostat thermostat = integrator.getThermostat();
    double* positions = flat(*data.positions);
    double* velocities = flat(*data.velocities);
    const int* index = bodies.siteParticles.data();
    // B(h/2) A(h) (NVE: one pass with the checks and the new sites), or B(h/2) A(h/2) O(h) A(h/2).
    if (thermostat == AxisThermostat::None)
        forEachBody(context, [&](int first, int last) {
            for (int b = first; b < last; b++) {
                firstHalf(b, half, h);
                checkAndPlace(b, positions);
            }
        });
    else {
        forEachBody(context, [&](int first, int last) {
            for (int b = first; b < last; b++)
                firstHalf(b, half, half);
        });
        const std::uint64_t seed = static_cast<std::uint64_t>(integrator.getSeedInUse());
        const std::uint64_t stepNumber = static_cast<std::uint64_t>(data.stepCount);
        const double kT = integrator.getThermostatTemperature();
        double alpha = 1.0;
        if (thermostat == AxisThermostat::CSVR) {
            forEachBody(context, [&](int first, int last) {
                for (int b = first; b < last; b++)
                    bodyValues[b] = OmmAxes::kineticEnergy(bodies.masses[b], &bodies.inertia[3 * b],
                                                           &state.momenta[3 * b], &state.angular[3 * b]);
            });
            double kinetic = 0.0;
            for (double value : bodyValues)  // in body order: the same sum whatever the threads
                kinetic += value;
            alpha = csvrScale(kinetic, kT, integrator.getDegreesOfFreedom(), h,
                              integrator.getThermostatRelaxationTime(), seed, stepNumber);
        }
        const double gamma = integrator.getThermostatFriction();
        const double gammaR = integrator.getThermostatRotationalFriction() < 0
                                  ? gamma
                                  : integrator.getThermostatRotationalFriction();
        forEachBody(context, [&](int first, int last) {
            double normals[6];
            for (int b = first; b < last; b++) {
                if (thermostat == AxisThermostat::Langevin) {
                    bodyNormals(seed, stepNumber, b, normals);
                    ornsteinUhlenbeck(bodies.masses[b], &bodies.inertia[3 * b], h, kT, gamma, gammaR, normals,
                                      &state.momenta[3 * b], &state.angular[3 * b]);
                }
                else
                    scaleMomenta(state, b, alpha);
                splittingFreeFlow(bodies, state, b, half);
                checkAndPlace(b, positions);
            }
        });
    }
    double largest = 0.0, deviated = 0.0;
    for (int b = 0; b < bodies.getNumBodies(); b++) {
        largest = std::fmax(largest, bodyValues[b]);
        deviated = std::fmax(deviated, bodyDeviations[b]);
    }
    if (!std::isfinite(largest))
        diverged(context, integrator, "the state became non-finite");
    if (deviated > MaxDeviationBeforeCorrection) {
        char detail[128];
        std::snprintf(detail, sizeof(detail), "the axes came out %.2g from orthonormal (max |u_i.u_j - delta_ij|)",
                      deviated);
        diverged(context, integrator, detail);
    }
    maxDeviation = std::fmax(maxDeviation, deviated);
    if (largest > MaxStepDisplacement) {
        char detail[128];
        std::snprintf(detail, sizeof(detail), "a site moved up to %.3g nm in one step", largest);
        diverged(context, integrator, detail);
    }
    context.computeVirtualSites();
    // The forces at the new sites, B(h/2) with them, and the new site velocities: one pass.
    context.calcForcesAndEnergy(true, false, integrator.getIntegrationForceGroups());
    std::vector<Vec3>& siteForces = *data.forces;
    for (int site : virtualSites)
        siteForces[site] = Vec3();
    const double* forces = flat(siteForces);
    forEachBody(context, [&](int first, int last) {
        for (int b = first; b < last; b++) {
            splittingForces(bodies, state, b, forces, index);
            splittingKick(bodies, state, b, half);
            bodyFlags[b] = finite(state.momenta, 3 * b, 3 * b + 3) && finite(state.angular, 3 * b, 3 * b + 3);
            reportedSiteVelocities(b, velocities, index);
        }
    });
    for (char flag : bodyFlags)
        if (!flag)
            diverged(context, integrator, "the forces became non-finite");
    remember(context);
    data.time += h;
    data.stepCount++;
}

std::vector<double> ReferenceIntegrateAxisStepKernel::kineticEnergies(ContextImpl& context,
                                                                      const AxisIntegrator& integrator) {
    // Translational and rotational of the reported momenta (the half-step ones of a thermostatted
    // splitting), then the same of the step boundary's.
    synchronize(context, integrator);
    double reported[2] = {0.0, 0.0}, boundary[2] = {0.0, 0.0};
    for (int b = 0; b < bodies.getNumBodies(); b++) {
        const double* p = &state.momenta[3 * b];
        boundary[0] += 0.5 * (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) / bodies.masses[b];
        boundary[1] += rotationalKineticEnergy(&bodies.inertia[3 * b], &state.angular[3 * b]);
        if (reportHalf != 0.0) {
            double momentum[3], angular[3];
            halfStepMomenta(bodies, state, b, reportHalf, momentum, angular);
            reported[0] += 0.5 * (momentum[0] * momentum[0] + momentum[1] * momentum[1] + momentum[2] * momentum[2]) /
                           bodies.masses[b];
            reported[1] += rotationalKineticEnergy(&bodies.inertia[3 * b], angular);
        }
    }
    if (reportHalf == 0.0)
        return {boundary[0], boundary[1], boundary[0], boundary[1]};
    return {reported[0], reported[1], boundary[0], boundary[1]};
}

double ReferenceIntegrateAxisStepKernel::deviation(int body) const {
    const double* axes = &state.axes[9 * body];
    double largest = 0.0;
    for (int i = 0; i < bodies.numAxes[body]; i++)
        for (int j = i; j < bodies.numAxes[body]; j++) {
            const double dot = axes[3 * i] * axes[3 * j] + axes[3 * i + 1] * axes[3 * j + 1] + axes[3 * i + 2] * axes[3 * j + 2];
            largest = std::fmax(largest, std::fabs(dot - (i == j ? 1.0 : 0.0)));
        }
    return largest;
}

std::vector<double> ReferenceIntegrateAxisStepKernel::constraintDeviations(ContextImpl& context,
                                                                          const AxisIntegrator& integrator) {
    synchronize(context, integrator);
    double now = 0.0;
    for (int b = 0; b < bodies.getNumBodies(); b++)
        now = std::fmax(now, deviation(b));
    return {now, std::fmax(now, maxDeviation)};
}

std::vector<double> ReferenceIntegrateAxisStepKernel::bodyState(ContextImpl& context,
                                                                const AxisIntegrator& integrator) {
    synchronize(context, integrator);
    std::vector<double> result;
    for (const std::vector<double>* part : {&state.centers, &state.momenta, &state.axes, &state.angular})
        result.insert(result.end(), part->begin(), part->end());
    return result;
}

void ReferenceIntegrateAxisStepKernel::createCheckpoint(ContextImpl& context, std::ostream& stream) const {
    (void) context;
    const char flag = valid ? 1 : 0;
    stream.write(&flag, 1);
    stream.write(reinterpret_cast<const char*>(&maxDeviation), sizeof(maxDeviation));
    for (const std::vector<double>* part : {&state.centers, &state.momenta, &state.axes, &state.angular,
                                            &state.centerForces, &state.axisForces})
        writeVector(stream, *part);
    const char hasPaper = paper && !moved ? 1 : 0;
    stream.write(&hasPaper, 1);
    if (hasPaper)
        paper->save(stream);
}

void ReferenceIntegrateAxisStepKernel::loadCheckpoint(ContextImpl& context, const AxisIntegrator& integrator,
                                                      std::istream& stream) {
    (void) context;
    takeUpBodies(integrator);
    char flag = 0;
    stream.read(&flag, 1);
    stream.read(reinterpret_cast<char*>(&maxDeviation), sizeof(maxDeviation));
    const std::size_t n = static_cast<std::size_t>(bodies.getNumBodies());
    readVector(stream, state.centers, 3 * n);
    readVector(stream, state.momenta, 3 * n);
    readVector(stream, state.axes, 9 * n);
    readVector(stream, state.angular, 3 * n);
    readVector(stream, state.centerForces, 3 * n);
    readVector(stream, state.axisForces, 9 * n);
    valid = flag != 0;
    // The Context's positions and velocities come from the same checkpoint: they are the body state's sites.
    trustContext = valid;
    char hasPaper = 0;
    stream.read(&hasPaper, 1);
    paper.reset();
    moved = false;
    if (hasPaper) {
        paper = std::make_unique<PaperStepper>(bodies, integrator.getStepSize(), 1.0, 1);
        paper->load(stream);
        paperTimestep = paper->getTimestep();
    }
}

} // namespace OmmAxes
