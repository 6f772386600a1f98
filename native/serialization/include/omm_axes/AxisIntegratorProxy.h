#ifndef OMM_AXES_AXIS_INTEGRATOR_PROXY_H_
#define OMM_AXES_AXIS_INTEGRATOR_PROXY_H_

/*
 * XmlSerializer proxies of the axis integrators: one proxy class, registered once per integrator class
 * (AxisIntegrator, AxisLangevinIntegrator, AxisCSVRIntegrator). The bodies, when set, travel with the
 * parameters, so that a deserialized integrator steps a Context of the same System on its own.
 */

#include "openmm/serialization/SerializationProxy.h"
#include <string>

namespace OmmAxes {

class AxisIntegratorProxy : public OpenMM::SerializationProxy {
public:
    explicit AxisIntegratorProxy(const std::string& typeName);
    void serialize(const void* object, OpenMM::SerializationNode& node) const override;
    void* deserialize(const OpenMM::SerializationNode& node) const override;
};

} // namespace OmmAxes

extern "C" void registerOmmAxesSerializationProxies();

#endif // OMM_AXES_AXIS_INTEGRATOR_PROXY_H_
