#include "omm_axes/AxisIntegrator.h"
#include "omm_axes/AxisKernels.h"
#include "omm_axes/BodyData.h"
#include "openmm/CMMotionRemover.h"
#include "openmm/OpenMMException.h"
#include "openmm/internal/ContextImpl.h"
#include "openmm/serialization/SerializationNode.h"
#include <cstdint>
#include <istream>
#include <ostream>
#include <random>
#include <stdexcept>

using namespace OpenMM;

namespace OmmAxes {

namespace {

/** Marks the integrator's part of a checkpoint: "OMMAXES1" as a little-endian word, then a layout version. */
constexpr std::uint64_t CheckpointMagic = 0x3153454d58414d4fULL;
constexpr int CheckpointVersion = 1;

template <typename T>
void writeVector(std::ostream& stream, const std::vector<T>& values) {
    std::uint64_t size = values.size();
    stream.write(reinterpret_cast<const char*>(&size), sizeof(size));
    if (size > 0)
        stream.write(reinterpret_cast<const char*>(values.data()), sizeof(T) * size);
}

template <typename T>
void readVector(std::istream& stream, std::vector<T>& values) {
    std::uint64_t size = 0;
    stream.read(reinterpret_cast<char*>(&size), sizeof(size));
    if (!stream || size > (1ULL << 34))
        throw OpenMMException("AxisIntegrator: the checkpoint is truncated or not one of an axis integrator");
    values.resize(size);
    if (size > 0)
        stream.read(reinterpret_cast<char*>(values.data()), sizeof(T) * size);
}

std::vector<int> asIntegers(const std::vector<double>& values, const char* name) {
    std::vector<int> result(values.size());
    for (std::size_t i = 0; i < values.size(); i++) {
        result[i] = static_cast<int>(values[i]);
        if (static_cast<double>(result[i]) != values[i])
            throw OpenMMException(std::string("AxisIntegrator.setBodies: ") + name + " must hold integers, got " +
                                  std::to_string(values[i]));
    }
    return result;
}

} // namespace

AxisIntegrator::AxisIntegrator(double stepSize, const std::string& method, int startSubsteps, int startIntervals)
    : thermostat(AxisThermostat::None), temperature(0.0), friction(0.0), rotationalFriction(-1.0),
      relaxationTime(0.0), requestedSeed(0), seedInUse(1), method(method), startSubsteps(startSubsteps),
      startIntervals(startIntervals), bodies(new BodyData()), bodyVersion(0),
      applyConstraints(true), removedDegreesOfFreedom(0), kernelReady(false) {
    if (method != "splitting" && method != "paper")
        throw OpenMMException("AxisIntegrator (native): unknown method '" + method +
                              "'; the native backend has 'splitting' and 'paper' (the others: backend=\"python\")");
    if (startSubsteps < 1 || startIntervals < 1 || startSubsteps * startIntervals < 5)
        throw OpenMMException("AxisIntegrator: the paper scheme's start needs startSubsteps * startIntervals >= 5 "
                              "(RK5 start values for the order-7 history), got " + std::to_string(startSubsteps) +
                              " * " + std::to_string(startIntervals));
    if (!(stepSize > 0))
        throw OpenMMException("AxisIntegrator: the step size must be positive, got " + std::to_string(stepSize) +
                              " ps");
    setStepSize(stepSize);
    setConstraintTolerance(1e-10);
}

AxisIntegrator::~AxisIntegrator() {
    delete bodies;
}

void AxisIntegrator::setSeed(int seed) {
    requestedSeed = seed;
    if (seed != 0) {
        seedInUse = seed;
        return;
    }
    std::random_device device;
    std::uniform_int_distribution<int> draw(1, 2147483647);
    seedInUse = draw(device);
}

void AxisIntegrator::setBodies(const std::vector<double>& masses, const std::vector<double>& numAxes,
                               const std::vector<double>& lambdas, const std::vector<double>& siteStart,
                               const std::vector<double>& bodyCoordinates, const std::vector<double>& siteMasses,
                               const std::vector<double>& siteParticles) {
    BodyData data;
    data.masses = masses;
    data.numAxes = asIntegers(numAxes, "numAxes");
    data.lambdas = lambdas;
    data.siteStart = asIntegers(siteStart, "siteStart");
    data.bodyCoordinates = bodyCoordinates;
    data.siteMasses = siteMasses;
    data.siteParticles = asIntegers(siteParticles, "siteParticles");
    try {
        data.finalize();
    }
    catch (const std::invalid_argument& error) {
        throw OpenMMException(error.what());
    }
    if (context != nullptr) {
        const int numParticles = context->getSystem().getNumParticles();
        for (int particle : data.siteParticles)
            if (particle < 0 || particle >= numParticles)
                throw OpenMMException("AxisIntegrator.setBodies: site particle " + std::to_string(particle) +
                                      " is not in the System of " + std::to_string(numParticles) + " particles");
    }
    *bodies = std::move(data);
    bodyVersion++;
}

bool AxisIntegrator::hasBodies() const {
    return bodies->getNumBodies() > 0;
}

int AxisIntegrator::getNumBodies() const {
    return bodies->getNumBodies();
}

int AxisIntegrator::getNumSites() const {
    return bodies->getNumSites();
}

const BodyData& AxisIntegrator::getBodyData() const {
    return *bodies;
}

std::vector<double> AxisIntegrator::getBodyArray(const std::string& name) const {
    auto integers = [](const std::vector<int>& values) { return std::vector<double>(values.begin(), values.end()); };
    if (name == "masses")
        return bodies->masses;
    if (name == "numAxes")
        return integers(bodies->numAxes);
    if (name == "lambdas")
        return bodies->lambdas;
    if (name == "siteStart")
        return integers(bodies->siteStart);
    if (name == "bodyCoordinates")
        return bodies->bodyCoordinates;
    if (name == "siteMasses")
        return bodies->siteMasses;
    if (name == "siteParticles")
        return integers(bodies->siteParticles);
    throw OpenMMException("AxisIntegrator.getBodyArray: unknown array '" + name +
                          "'; use one of masses, numAxes, lambdas, siteStart, bodyCoordinates, siteMasses, "
                          "siteParticles");
}

int AxisIntegrator::getDegreesOfFreedom() const {
    return bodies->getDegreesOfFreedom() - removedDegreesOfFreedom;
}

void AxisIntegrator::checkBound() const {
    if (context == nullptr)
        throw OpenMMException("AxisIntegrator: not attached to a Context; create one with Simulation(...) or "
                              "openmm.Context(system, integrator)");
    if (!hasBodies())
        throw OpenMMException("AxisIntegrator: no bodies were handed over; step it through omm_axes.AxisIntegrator "
                              "(backend=\"native\"), which finds them in the System");
}

void AxisIntegrator::initialize(ContextImpl& contextRef) {
    if (owner != nullptr && &contextRef.getOwner() != owner)
        throw OpenMMException("This Integrator is already bound to a context");
    context = &contextRef;
    owner = &contextRef.getOwner();
    const System& system = contextRef.getSystem();
    removedDegreesOfFreedom = 0;
    for (int i = 0; i < system.getNumForces(); i++)
        if (dynamic_cast<const CMMotionRemover*>(&system.getForce(i)) != nullptr)
            removedDegreesOfFreedom = 3;
    kernel = context->getPlatform().createKernel(IntegrateAxisStepKernel::Name(), contextRef);
    kernel.getAs<IntegrateAxisStepKernel>().initialize(system, *this);
    kernelReady = true;
}

void AxisIntegrator::stateChanged(State::DataType changed) {
    if (context != nullptr && kernelReady &&
        (changed == State::Positions || changed == State::Velocities))
        kernel.getAs<IntegrateAxisStepKernel>().contextChanged();
}

void AxisIntegrator::cleanup() {
    kernelReady = false;
    kernel = Kernel();
}

std::vector<std::string> AxisIntegrator::getKernelNames() {
    return {IntegrateAxisStepKernel::Name()};
}

void AxisIntegrator::step(int steps) {
    checkBound();
    if (steps < 0)
        throw OpenMMException("AxisIntegrator.step: steps must be non-negative, got " + std::to_string(steps));
    IntegrateAxisStepKernel& stepKernel = kernel.getAs<IntegrateAxisStepKernel>();
    for (int i = 0; i < steps; i++) {
        context->updateContextState();
        stepKernel.execute(*context, *this);
    }
}

double AxisIntegrator::computeKineticEnergy() {
    if (!hasBodies()) {
        // Before the bodies are handed over (a getState right after the Context is made): the particles' own.
        std::vector<Vec3> velocities;
        context->getVelocities(velocities);
        const System& system = context->getSystem();
        double energy = 0.0;
        for (int i = 0; i < system.getNumParticles(); i++)
            energy += 0.5 * system.getParticleMass(i) * velocities[i].dot(velocities[i]);
        return energy;
    }
    std::vector<double> parts = kernel.getAs<IntegrateAxisStepKernel>().kineticEnergies(*context, *this);
    return parts[0] + parts[1];
}

std::vector<double> AxisIntegrator::getKineticEnergies() {
    checkBound();
    return kernel.getAs<IntegrateAxisStepKernel>().kineticEnergies(*context, *this);
}

std::vector<double> AxisIntegrator::getConstraintDeviations() {
    checkBound();
    return kernel.getAs<IntegrateAxisStepKernel>().constraintDeviations(*context, *this);
}

std::vector<double> AxisIntegrator::getBodyState() {
    checkBound();
    return kernel.getAs<IntegrateAxisStepKernel>().bodyState(*context, *this);
}

void AxisIntegrator::createCheckpoint(std::ostream& stream) const {
    stream.write(reinterpret_cast<const char*>(&CheckpointMagic), sizeof(CheckpointMagic));
    stream.write(reinterpret_cast<const char*>(&CheckpointVersion), sizeof(CheckpointVersion));
    const std::string type = getTypeName();
    writeVector(stream, std::vector<char>(type.begin(), type.end()));
    const double parameters[4] = {temperature, friction, rotationalFriction, relaxationTime};
    stream.write(reinterpret_cast<const char*>(parameters), sizeof(parameters));
    stream.write(reinterpret_cast<const char*>(&seedInUse), sizeof(seedInUse));
    const BodyData& b = *bodies;
    writeVector(stream, b.masses);
    writeVector(stream, b.numAxes);
    writeVector(stream, b.lambdas);
    writeVector(stream, b.siteStart);
    writeVector(stream, b.bodyCoordinates);
    writeVector(stream, b.siteMasses);
    writeVector(stream, b.siteParticles);
    kernel.getAs<const IntegrateAxisStepKernel>().createCheckpoint(*context, stream);
}

void AxisIntegrator::loadCheckpoint(std::istream& stream) {
    std::uint64_t magic = 0;
    int version = 0;
    stream.read(reinterpret_cast<char*>(&magic), sizeof(magic));
    stream.read(reinterpret_cast<char*>(&version), sizeof(version));
    if (!stream || magic != CheckpointMagic)
        throw OpenMMException("AxisIntegrator: this checkpoint was not saved by an axis integrator of the native "
                              "backend; load it into the integrator that saved it, or take positions and "
                              "velocities from a state file with context.setState");
    if (version != CheckpointVersion)
        throw OpenMMException("AxisIntegrator: checkpoint layout " + std::to_string(version) + ", this build reads " +
                              std::to_string(CheckpointVersion) + "; load it with the version that saved it");
    std::vector<char> type;
    readVector(stream, type);
    if (std::string(type.begin(), type.end()) != getTypeName())
        throw OpenMMException("AxisIntegrator: this checkpoint was saved with another kind of integrator (" +
                              std::string(type.begin(), type.end()) + ") than this " + getTypeName() +
                              ": load it into the integrator that saved it, or take only positions and velocities "
                              "from a state file with context.setState");
    double parameters[4];
    stream.read(reinterpret_cast<char*>(parameters), sizeof(parameters));
    temperature = parameters[0];
    friction = parameters[1];
    rotationalFriction = parameters[2];
    relaxationTime = parameters[3];
    stream.read(reinterpret_cast<char*>(&seedInUse), sizeof(seedInUse));
    BodyData data;
    readVector(stream, data.masses);
    readVector(stream, data.numAxes);
    readVector(stream, data.lambdas);
    readVector(stream, data.siteStart);
    readVector(stream, data.bodyCoordinates);
    readVector(stream, data.siteMasses);
    readVector(stream, data.siteParticles);
    if (!data.masses.empty()) {
        try {
            data.finalize();
        }
        catch (const std::invalid_argument& error) {
            throw OpenMMException(error.what());
        }
        *bodies = std::move(data);
        bodyVersion++;
    }
    kernel.getAs<IntegrateAxisStepKernel>().loadCheckpoint(*context, *this, stream);
}

void AxisIntegrator::serializeParameters(SerializationNode& node) const {
    node.setIntProperty("version", 1);
    node.setStringProperty("omm_axes_integrator", getTypeName());
    node.setDoubleProperty("temperature", temperature);
    node.setDoubleProperty("friction", friction);
    node.setDoubleProperty("rotationalFriction", rotationalFriction);
    node.setDoubleProperty("relaxationTime", relaxationTime);
    node.setIntProperty("seedInUse", seedInUse);
}

void AxisIntegrator::deserializeParameters(const SerializationNode& node) {
    // A state of another integrator (OpenMM's own, or another axis integrator) brings positions and
    // velocities, which the next step takes up; its parameters are not this integrator's and are left alone.
    if (!node.hasProperty("omm_axes_integrator") || node.getStringProperty("omm_axes_integrator") != getTypeName())
        return;
    temperature = node.getDoubleProperty("temperature");
    friction = node.getDoubleProperty("friction");
    rotationalFriction = node.getDoubleProperty("rotationalFriction");
    relaxationTime = node.getDoubleProperty("relaxationTime");
    seedInUse = node.getIntProperty("seedInUse");
}

} // namespace OmmAxes
