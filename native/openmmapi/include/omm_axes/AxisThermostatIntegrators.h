#ifndef OMM_AXES_AXIS_THERMOSTAT_INTEGRATORS_H_
#define OMM_AXES_AXIS_THERMOSTAT_INTEGRATORS_H_

/*
 * The thermostatted splitting B(h/2) A(h/2) O(h) A(h/2) B(h/2) (omm_axes/core/thermostats.py), shaped like
 * OpenMM's LangevinMiddleIntegrator: O is the exact Ornstein-Uhlenbeck flow of the centre momenta and of
 * the principal components of the angular momenta (AxisLangevinIntegrator), or Bussi's stochastic velocity
 * rescaling of the total kinetic energy (AxisCSVRIntegrator). The draws of a step are keyed by the seed
 * and OpenMM's step count (counter-based Philox), so a checkpoint continues bit-identically.
 */

#include "omm_axes/AxisIntegrator.h"

namespace OmmAxes {

class AxisLangevinIntegrator : public AxisIntegrator {
public:
    /**
     * @param temperature   heat bath temperature (K)
     * @param frictionCoeff translational friction gamma (1/ps)
     * @param stepSize      h (ps)
     */
    AxisLangevinIntegrator(double temperature, double frictionCoeff, double stepSize);
    double getTemperature() const {
        return temperature;
    }
    void setTemperature(double temperature);
    double getFriction() const {
        return friction;
    }
    void setFriction(double friction);
    /** gamma_r (1/ps); negative: the translational friction. */
    double getRotationalFriction() const {
        return rotationalFriction;
    }
    void setRotationalFriction(double friction);
    int getRandomNumberSeed() const {
        return requestedSeed;
    }
    /** 0 picks a seed at random (kept in checkpoints). */
    void setRandomNumberSeed(int seed) {
        setSeed(seed);
    }

protected:
    std::string getTypeName() const override {
        return "AxisLangevinIntegrator";
    }
};

class AxisCSVRIntegrator : public AxisIntegrator {
public:
    /**
     * @param temperature    heat bath temperature (K)
     * @param relaxationTime tau (ps), positive
     * @param stepSize       h (ps)
     */
    AxisCSVRIntegrator(double temperature, double relaxationTime, double stepSize);
    double getTemperature() const {
        return temperature;
    }
    void setTemperature(double temperature);
    double getRelaxationTime() const {
        return relaxationTime;
    }
    void setRelaxationTime(double relaxationTime);
    int getRandomNumberSeed() const {
        return requestedSeed;
    }
    void setRandomNumberSeed(int seed) {
        setSeed(seed);
    }

protected:
    std::string getTypeName() const override {
        return "AxisCSVRIntegrator";
    }
};

} // namespace OmmAxes

#endif // OMM_AXES_AXIS_THERMOSTAT_INTEGRATORS_H_
