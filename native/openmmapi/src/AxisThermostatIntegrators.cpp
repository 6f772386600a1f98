#include "omm_axes/AxisThermostatIntegrators.h"
#include "openmm/OpenMMException.h"
#include <cmath>
#include <string>

using namespace OpenMM;

namespace OmmAxes {

namespace {

double checkedTemperature(double value) {
    if (!(value >= 0) || !std::isfinite(value))
        throw OpenMMException("temperature must be non-negative (K), got " + std::to_string(value));
    return value;
}

double checkedRate(double value, const char* name) {
    if (!(value >= 0) || !std::isfinite(value))
        throw OpenMMException(std::string(name) + " must be a non-negative rate (1/ps), got " + std::to_string(value));
    return value;
}

} // namespace

AxisLangevinIntegrator::AxisLangevinIntegrator(double temperature, double frictionCoeff, double stepSize)
    : AxisIntegrator(stepSize) {
    thermostat = AxisThermostat::Langevin;
    setTemperature(temperature);
    setFriction(frictionCoeff);
    setSeed(0);
}

void AxisLangevinIntegrator::setTemperature(double value) {
    temperature = checkedTemperature(value);
}

void AxisLangevinIntegrator::setFriction(double value) {
    friction = checkedRate(value, "frictionCoeff");
}

void AxisLangevinIntegrator::setRotationalFriction(double value) {
    rotationalFriction = value < 0 ? -1.0 : checkedRate(value, "rotational_friction");
}

AxisCSVRIntegrator::AxisCSVRIntegrator(double temperature, double relaxationTime, double stepSize)
    : AxisIntegrator(stepSize) {
    thermostat = AxisThermostat::CSVR;
    setTemperature(temperature);
    setRelaxationTime(relaxationTime);
    setSeed(0);
}

void AxisCSVRIntegrator::setTemperature(double value) {
    temperature = checkedTemperature(value);
}

void AxisCSVRIntegrator::setRelaxationTime(double value) {
    if (!(value > 0) || !std::isfinite(value))
        throw OpenMMException("relaxationTime must be positive (ps), got " + std::to_string(value));
    relaxationTime = value;
}

} // namespace OmmAxes
