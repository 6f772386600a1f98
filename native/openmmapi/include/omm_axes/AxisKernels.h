#ifndef OMM_AXES_AXIS_KERNELS_H_
#define OMM_AXES_AXIS_KERNELS_H_

/* The kernel interface of the axis integrators: one kernel holds the body state on its platform. */

#include "omm_axes/AxisIntegrator.h"
#include "openmm/KernelImpl.h"
#include "openmm/System.h"
#include <iosfwd>
#include <string>
#include <vector>

namespace OmmAxes {

class IntegrateAxisStepKernel : public OpenMM::KernelImpl {
public:
    static std::string Name() {
        return "OmmAxes_IntegrateAxisStep";
    }
    IntegrateAxisStepKernel(std::string name, const OpenMM::Platform& platform) : OpenMM::KernelImpl(name, platform) {
    }
    virtual void initialize(const OpenMM::System& system, const AxisIntegrator& integrator) = 0;
    /** One step of the integrator's scheme; the Context's updateContextState() has been called. */
    virtual void execute(OpenMM::ContextImpl& context, const AxisIntegrator& integrator) = 0;
    /** Take up whatever changed in the Context since the last write (see AxisIntegrator.h). */
    virtual void synchronize(OpenMM::ContextImpl& context, const AxisIntegrator& integrator) = 0;
    /** OpenMM says the Context's positions or velocities were set (setPositions, setState, ...). */
    virtual void contextChanged() = 0;
    /**
     * {translational, rotational} kinetic energy (kJ/mol) of the momenta reported in the Context (the half-step
     * ones of a thermostatted splitting, the state's otherwise), then {translational, rotational} of the state's.
     */
    virtual std::vector<double> kineticEnergies(OpenMM::ContextImpl& context, const AxisIntegrator& integrator) = 0;
    /** {max |u_i.u_j - delta_ij| of the state now, its largest after any step since the start}. */
    virtual std::vector<double> constraintDeviations(OpenMM::ContextImpl& context, const AxisIntegrator& integrator) = 0;
    /** Centres, momenta, axes, angular momenta as one flat array. */
    virtual std::vector<double> bodyState(OpenMM::ContextImpl& context, const AxisIntegrator& integrator) = 0;
    virtual void createCheckpoint(OpenMM::ContextImpl& context, std::ostream& stream) const = 0;
    virtual void loadCheckpoint(OpenMM::ContextImpl& context, const AxisIntegrator& integrator,
                                std::istream& stream) = 0;
};

} // namespace OmmAxes

#endif // OMM_AXES_AXIS_KERNELS_H_
