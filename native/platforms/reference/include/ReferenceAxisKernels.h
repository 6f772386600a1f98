#ifndef OMM_AXES_REFERENCE_AXIS_KERNELS_H_
#define OMM_AXES_REFERENCE_AXIS_KERNELS_H_

/*
 * The axis integrators' step on the Reference platform and on every platform derived from it (CPU): the
 * body state in double precision, the per-body work of native/core over OpenMM's thread pool, positions,
 * velocities and forces read and written in the platform's own arrays (ReferencePlatform::PlatformData).
 */

#include "omm_axes/AxisKernels.h"
#include "omm_axes/BodyData.h"
#include "ReferencePaperStepper.h"
#include "openmm/Vec3.h"
#include "openmm/internal/ThreadPool.h"
#include <functional>
#include <memory>
#include <string>
#include <vector>

namespace OmmAxes {

class ReferenceIntegrateAxisStepKernel : public IntegrateAxisStepKernel {
public:
    ReferenceIntegrateAxisStepKernel(std::string name, const OpenMM::Platform& platform)
        : IntegrateAxisStepKernel(name, platform) {
    }
    void initialize(const OpenMM::System& system, const AxisIntegrator& integrator) override;
    void execute(OpenMM::ContextImpl& context, const AxisIntegrator& integrator) override;
    void synchronize(OpenMM::ContextImpl& context, const AxisIntegrator& integrator) override;
    void contextChanged() override {
        changed = true;
    }
    std::vector<double> kineticEnergies(OpenMM::ContextImpl& context, const AxisIntegrator& integrator) override;
    std::vector<double> bodyState(OpenMM::ContextImpl& context, const AxisIntegrator& integrator) override;
    std::vector<double> constraintDeviations(OpenMM::ContextImpl& context, const AxisIntegrator& integrator) override;
    void createCheckpoint(OpenMM::ContextImpl& context, std::ostream& stream) const override;
    void loadCheckpoint(OpenMM::ContextImpl& context, const AxisIntegrator& integrator,
                        std::istream& stream) override;

private:
    /** Run task(first, last) over contiguous ranges of bodies, one per thread of the pool. */
    void forEachBody(OpenMM::ContextImpl& context, const std::function<void(int, int)>& task);
    void takeUpBodies(const AxisIntegrator& integrator);
    /** The whole state from the Context's sites (after OpenMM's constraint solver where it applies). */
    void project(OpenMM::ContextImpl& context, const AxisIntegrator& integrator);
    void writePositions(OpenMM::ContextImpl& context);
    /** The site velocities the integrator reports: the state's, or the half-step ones (reportHalf). */
    void writeVelocities(OpenMM::ContextImpl& context);
    void reportedSiteVelocities(int body, double* velocities, const int* index) const;
    void computeForces(OpenMM::ContextImpl& context, const AxisIntegrator& integrator);
    /** Keep what the Context now holds, to recognise at the next step what others changed. */
    void remember(OpenMM::ContextImpl& context);
    /** One step of the paper scheme (ReferencePaperStepper.h, forces from the Context). */
    void executePaper(OpenMM::ContextImpl& context, const AxisIntegrator& integrator);
    /** The paper scheme's y (R, R-dot, U, U-dot per body) from the body state; its history restarts. */
    void startPaper(const AxisIntegrator& integrator);
    /** The body state, sites and velocities from the paper scheme's y. */
    void takeUpPaperState(OpenMM::ContextImpl& context);
    /** The per-body parts of a step (see execute). */
    void keepBody(int body);
    void firstHalf(int body, double half, double flow);
    void checkAndPlace(int body, double* positions);
    /** max |u_i.u_j - delta_ij| over the dynamical axes of body b. */
    double deviation(int body) const;
    /** Undo a failed step and throw the one-line error. */
    [[noreturn]] void diverged(OpenMM::ContextImpl& context, const AxisIntegrator& integrator,
                               const std::string& detail);

    BodyData bodies;
    BodyState state, previous;
    int bodyVersion = -1;
    bool valid = false;         // the body state describes the Context (else: project at the next step)
    bool trustContext = false;  // after a checkpoint: the Context's sites are the body state's
    bool changed = false;       // positions or velocities were set from outside since the last write
    bool watch = false;         // the System has Forces that move particles between steps (barostats, ...)
    std::vector<OpenMM::Vec3> writtenPositions, writtenVelocities;
    std::vector<int> virtualSites;  // particles OpenMM places (their force rows are cleared)
    std::vector<char> bodyFlags;
    std::vector<double> bodyValues, bodyDeviations;
    std::unique_ptr<PaperStepper> paper;  // the paper scheme's state and history (method "paper")
    double paperTimestep = 0.0;
    bool moved = false;  // synchronize took up a change: the paper scheme starts again from it
    double maxDeviation = 0.0;
    // h/2 for the thermostatted splitting, which reports the half-step momenta P' = P - (h/2) F_R,
    // L'_k = L_k - (h/2) u_k.tau (thermostatted.py eq. (1)) and takes velocities handed in as such; 0 otherwise.
    double reportHalf = 0.0;
};

} // namespace OmmAxes

#endif // OMM_AXES_REFERENCE_AXIS_KERNELS_H_
