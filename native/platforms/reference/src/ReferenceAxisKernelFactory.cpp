/*
 * The plugin entry points: the kernel factory is registered on every platform that is a ReferencePlatform,
 * which includes the CPU platform (CpuPlatform derives from it and keeps its state in the same arrays).
 */

#include "ReferenceAxisKernels.h"
#include "openmm/KernelFactory.h"
#include "openmm/OpenMMException.h"
#include "openmm/reference/ReferencePlatform.h"

using namespace OpenMM;

namespace OmmAxes {

class ReferenceAxisKernelFactory : public KernelFactory {
public:
    KernelImpl* createKernelImpl(std::string name, const Platform& platform, ContextImpl& context) const override {
        (void) context;
        if (name == IntegrateAxisStepKernel::Name())
            return new ReferenceIntegrateAxisStepKernel(name, platform);
        throw OpenMMException("omm_axes plugin: no kernel '" + name + "' on the " + platform.getName() + " platform");
    }
};

} // namespace OmmAxes

extern "C" OPENMM_EXPORT void registerPlatforms() {
}

extern "C" OPENMM_EXPORT void registerKernelFactories() {
    for (int i = 0; i < Platform::getNumPlatforms(); i++) {
        Platform& platform = Platform::getPlatform(i);
        if (dynamic_cast<ReferencePlatform*>(&platform) != nullptr)
            platform.registerKernelFactory(OmmAxes::IntegrateAxisStepKernel::Name(),
                                           new OmmAxes::ReferenceAxisKernelFactory());
    }
}
