#ifndef OMM_AXES_AXIS_INTEGRATOR_H_
#define OMM_AXES_AXIS_INTEGRATOR_H_

/*
 * AxisIntegrator: rigid-body dynamics in principal-axis coordinates (Perram & Petersen) as an
 * OpenMM::Integrator, stepped by OpenMM itself. The Python package (omm_axes/openmm/native.py) finds the
 * bodies of the System once and hands them over as flat arrays (setBodies); this class and its kernels
 * then do every step inside OpenMM:
 *
 *   updateContextState()            CMMotionRemover, MonteCarloBarostat act as for OpenMM's integrators
 *   take up the Context's state     what changed since the last step (a barostat's rigid move of a
 *                                   molecule, the motion remover's shift, setPositions/setState) is taken
 *                                   into the bodies: translations exactly, anything else projected onto
 *                                   rigid motion (after OpenMM's constraint solver when the constraints
 *                                   are independent)
 *   the scheme's per-body work      the splitting K(h/2) A(h) K(h/2) (omm_axes/core/splitting.py), the
 *                                   thermostatted B A O A B (omm_axes/core/thermostats.py), one force
 *                                   evaluation of the Context per step; bodies in parallel
 *   virtual sites                   placed by OpenMM (computeVirtualSites)
 *
 * A step that leaves the physical regime (non-finite, a site moving more than 0.1 nm) is undone: the
 * Context keeps the last good state and an OpenMMException says so in one line.
 *
 * Arrays of setBodies (MD units: nm, dalton), see native/core/include/omm_axes/BodyData.h:
 *   masses (n_bodies), numAxes (n_bodies), lambdas (3 n_bodies), siteStart (n_bodies + 1),
 *   bodyCoordinates (3 n_sites), siteMasses (n_sites), siteParticles (n_sites).
 * Integer arrays are passed as doubles (exact), so that one typemap of OpenMM's serves every array.
 */

#include "openmm/Integrator.h"
#include "openmm/Kernel.h"
#include <string>
#include <vector>

namespace OmmAxes {

struct BodyData;

/** The stochastic factor O(h) in the middle of the splitting. */
enum class AxisThermostat { None = 0, Langevin = 1, CSVR = 2 };

class AxisIntegrator : public OpenMM::Integrator {
public:
    /**
     * @param stepSize        the step h (ps)
     * @param method          "splitting", or "paper" (RK5 start, Gear's seventh-order predictor-corrector in the
     *                        Lagrangian form, the section-4 correction after every step)
     * @param startSubsteps   the paper scheme's start: RK5 steps of h / startSubsteps ...
     * @param startIntervals  ... for startIntervals steps of OpenMM, then the predictor-corrector at h
     */
    explicit AxisIntegrator(double stepSize, const std::string& method = "splitting", int startSubsteps = 4,
                            int startIntervals = 2);
    int getStartSubsteps() const {
        return startSubsteps;
    }
    int getStartIntervals() const {
        return startIntervals;
    }
    ~AxisIntegrator();
    /** The scheme's name. */
    const std::string& getMethod() const {
        return method;
    }
    /** Advance steps steps of the step size; time and step count advance as for VerletIntegrator. */
    void step(int steps) override;

    /** Hand over the bodies (arrays in the header comment); replaces any earlier ones. */
    void setBodies(const std::vector<double>& masses, const std::vector<double>& numAxes,
                   const std::vector<double>& lambdas, const std::vector<double>& siteStart,
                   const std::vector<double>& bodyCoordinates, const std::vector<double>& siteMasses,
                   const std::vector<double>& siteParticles);
    /** Whether bodies are set (by setBodies, a checkpoint or a deserialized copy). */
    bool hasBodies() const;
    int getNumBodies() const;
    int getNumSites() const;
    /** One flat array of the body description, in the order of setBodies (for serialization and tests). */
    std::vector<double> getBodyArray(const std::string& name) const;
    const BodyData& getBodyData() const;
    /** Incremented by every setBodies: the kernel takes up new bodies when it changes. */
    int getBodyVersion() const {
        return bodyVersion;
    }
    /** Whether a foreign state is first made rigid by OpenMM's constraint solver (false for dependent constraints). */
    bool getApplyConstraints() const {
        return applyConstraints;
    }
    void setApplyConstraints(bool apply) {
        applyConstraints = apply;
    }
    /** 6 per non-linear body, 5 per linear body, 3 per free particle, minus 3 with a CMMotionRemover. */
    int getDegreesOfFreedom() const;
    /** Degrees of freedom removed by a CMMotionRemover (found at initialize, 0 before). */
    int getRemovedDegreesOfFreedom() const {
        return removedDegreesOfFreedom;
    }
    /**
     * {translational, rotational} kinetic energy of the bodies (kJ/mol) of the reported momenta (the half-step
     * ones for the thermostats), then the same of the step boundary's, after taking up the Context's state.
     */
    std::vector<double> getKineticEnergies();
    /** {max |u_i.u_j - delta_ij| over the dynamical axes now, its largest after any step since the start}. */
    std::vector<double> getConstraintDeviations();
    /**
     * The body state as one flat array: centres (3 n), momenta (3 n), axes (9 n), body-frame angular momenta
     * (3 n), after taking up the Context's state.
     */
    std::vector<double> getBodyState();

    /** The thermostat and its parameters (None for NVE). */
    AxisThermostat getThermostat() const {
        return thermostat;
    }
    /** Heat bath temperature (K); for the thermostatted subclasses. */
    double getThermostatTemperature() const {
        return temperature;
    }
    double getThermostatFriction() const {
        return friction;
    }
    /** Rotational friction (1/ps); negative follows the translational friction. */
    double getThermostatRotationalFriction() const {
        return rotationalFriction;
    }
    double getThermostatRelaxationTime() const {
        return relaxationTime;
    }
    /** The seed the draws are keyed by (never 0 once set; 0 picks one at random when set). */
    int getSeedInUse() const {
        return seedInUse;
    }
    int getRequestedSeed() const {
        return requestedSeed;
    }

protected:
    void initialize(OpenMM::ContextImpl& context) override;
    void cleanup() override;
    std::vector<std::string> getKernelNames() override;
    double computeKineticEnergy() override;
    bool kineticEnergyRequiresForce() const override {
        return false;
    }
    void stateChanged(OpenMM::State::DataType changed) override;
    void createCheckpoint(std::ostream& stream) const override;
    void loadCheckpoint(std::istream& stream) override;
    void serializeParameters(OpenMM::SerializationNode& node) const override;
    void deserializeParameters(const OpenMM::SerializationNode& node) override;
    /** The class name written into states and serialized copies. */
    virtual std::string getTypeName() const {
        return "AxisIntegrator";
    }
    void setSeed(int seed);

    AxisThermostat thermostat;
    double temperature, friction, rotationalFriction, relaxationTime;
    int requestedSeed, seedInUse;

private:
    friend class AxisIntegratorProxy;
    void checkBound() const;
    std::string method;
    int startSubsteps, startIntervals;
    BodyData* bodies;
    int bodyVersion;
    bool applyConstraints;
    int removedDegreesOfFreedom;
    OpenMM::Kernel kernel;
    bool kernelReady;
};

} // namespace OmmAxes

#endif // OMM_AXES_AXIS_INTEGRATOR_H_
