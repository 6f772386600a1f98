#include "omm_axes/AxisIntegratorProxy.h"
#include "omm_axes/AxisThermostatIntegrators.h"
#include "omm_axes/BodyData.h"
#include "openmm/OpenMMException.h"
#include "openmm/serialization/SerializationNode.h"
#include <cstdio>
#include <sstream>
#include <typeinfo>
#include <vector>

using namespace OpenMM;

namespace OmmAxes {

namespace {

const char* const BodyArrays[] = {"masses", "numAxes", "lambdas", "siteStart", "bodyCoordinates", "siteMasses",
                                  "siteParticles"};

/** Doubles as text that reads back bit for bit (17 significant digits). */
std::string encode(const std::vector<double>& values) {
    std::string text;
    char number[32];
    for (std::size_t i = 0; i < values.size(); i++) {
        std::snprintf(number, sizeof(number), i == 0 ? "%.17g" : " %.17g", values[i]);
        text += number;
    }
    return text;
}

std::vector<double> decode(const std::string& text) {
    std::vector<double> values;
    std::istringstream stream(text);
    std::string word;
    while (stream >> word)
        values.push_back(std::strtod(word.c_str(), nullptr));
    return values;
}

} // namespace

AxisIntegratorProxy::AxisIntegratorProxy(const std::string& typeName) : SerializationProxy(typeName) {
}

void AxisIntegratorProxy::serialize(const void* object, SerializationNode& node) const {
    const AxisIntegrator& integrator = *reinterpret_cast<const AxisIntegrator*>(object);
    node.setIntProperty("version", 1);
    node.setStringProperty("method", integrator.getMethod());
    node.setIntProperty("startSubsteps", integrator.getStartSubsteps());
    node.setIntProperty("startIntervals", integrator.getStartIntervals());
    node.setDoubleProperty("stepSize", integrator.getStepSize());
    node.setDoubleProperty("constraintTolerance", integrator.getConstraintTolerance());
    node.setIntProperty("integrationForceGroups", integrator.getIntegrationForceGroups());
    node.setDoubleProperty("temperature", integrator.temperature);
    node.setDoubleProperty("friction", integrator.friction);
    node.setDoubleProperty("rotationalFriction", integrator.rotationalFriction);
    node.setDoubleProperty("relaxationTime", integrator.relaxationTime);
    node.setIntProperty("randomSeed", integrator.requestedSeed);
    node.setIntProperty("seedInUse", integrator.seedInUse);
    node.setBoolProperty("applyConstraints", integrator.applyConstraints);
    if (integrator.hasBodies()) {
        SerializationNode& bodies = node.createChildNode("Bodies");
        for (const char* name : BodyArrays)
            bodies.setStringProperty(name, encode(integrator.getBodyArray(name)));
    }
}

void* AxisIntegratorProxy::deserialize(const SerializationNode& node) const {
    if (node.getIntProperty("version") != 1)
        throw OpenMMException(getTypeName() + ": unsupported version " + std::to_string(node.getIntProperty("version")) +
                              " of the serialized integrator; read it with the omm_axes version that wrote it");
    const double stepSize = node.getDoubleProperty("stepSize");
    AxisIntegrator* integrator;
    if (getTypeName() == "AxisLangevinIntegrator") {
        AxisLangevinIntegrator* langevin = new AxisLangevinIntegrator(node.getDoubleProperty("temperature"),
                                                                      node.getDoubleProperty("friction"), stepSize);
        langevin->setRotationalFriction(node.getDoubleProperty("rotationalFriction"));
        integrator = langevin;
    }
    else if (getTypeName() == "AxisCSVRIntegrator")
        integrator = new AxisCSVRIntegrator(node.getDoubleProperty("temperature"),
                                            node.getDoubleProperty("relaxationTime"), stepSize);
    else
        integrator = new AxisIntegrator(stepSize, node.getStringProperty("method"), node.getIntProperty("startSubsteps"),
                                        node.getIntProperty("startIntervals"));
    try {
        integrator->setConstraintTolerance(node.getDoubleProperty("constraintTolerance"));
        integrator->setIntegrationForceGroups(node.getIntProperty("integrationForceGroups"));
        integrator->requestedSeed = node.getIntProperty("randomSeed");
        integrator->seedInUse = node.getIntProperty("seedInUse");
        integrator->applyConstraints = node.getBoolProperty("applyConstraints");
        for (const SerializationNode& child : node.getChildren())
            if (child.getName() == "Bodies") {
                std::vector<std::vector<double>> arrays;
                for (const char* name : BodyArrays)
                    arrays.push_back(decode(child.getStringProperty(name)));
                integrator->setBodies(arrays[0], arrays[1], arrays[2], arrays[3], arrays[4], arrays[5], arrays[6]);
            }
    }
    catch (...) {
        delete integrator;
        throw;
    }
    return integrator;
}

} // namespace OmmAxes

#if defined(WIN32)
#error "the omm_axes plugin is built for Linux and macOS"
#else
extern "C" void __attribute__((constructor)) registerOmmAxesSerializationProxies() {
    using namespace OmmAxes;
    SerializationProxy::registerProxy(typeid(AxisIntegrator), new AxisIntegratorProxy("AxisIntegrator"));
    SerializationProxy::registerProxy(typeid(AxisLangevinIntegrator),
                                      new AxisIntegratorProxy("AxisLangevinIntegrator"));
    SerializationProxy::registerProxy(typeid(AxisCSVRIntegrator), new AxisIntegratorProxy("AxisCSVRIntegrator"));
}
#endif
