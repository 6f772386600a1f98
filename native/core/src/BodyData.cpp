#include "omm_axes/BodyData.h"
#include <cmath>
#include <stdexcept>
#include <string>

namespace OmmAxes {

namespace {

void requireSize(const char* name, std::size_t size, std::size_t expected) {
    if (size != expected)
        throw std::invalid_argument(std::string("BodyData: ") + name + " has " + std::to_string(size) +
                                    " entries, expected " + std::to_string(expected) + "; size it as BodyData.h says");
}

} // namespace

void BodyData::finalize() {
    const std::size_t n = masses.size();
    if (n == 0)
        throw std::invalid_argument("BodyData: no bodies; give at least one body");
    requireSize("numAxes", numAxes.size(), n);
    requireSize("lambdas", lambdas.size(), 3 * n);
    requireSize("siteStart", siteStart.size(), n + 1);
    const std::size_t sites = static_cast<std::size_t>(siteStart[n]);
    requireSize("bodyCoordinates", bodyCoordinates.size(), 3 * sites);
    requireSize("siteMasses", siteMasses.size(), sites);
    if (siteParticles.empty()) {
        siteParticles.resize(sites);
        for (std::size_t s = 0; s < sites; s++)
            siteParticles[s] = static_cast<int>(s);
    }
    requireSize("siteParticles", siteParticles.size(), sites);
    inertia.assign(3 * n, 0.0);
    offPlane.assign(n, 0);
    radii.assign(n, 0.0);
    for (std::size_t b = 0; b < n; b++) {
        const std::string which = "body " + std::to_string(b);
        if (!(masses[b] > 0 && std::isfinite(masses[b])))
            throw std::invalid_argument("BodyData: " + which + " has mass " + std::to_string(masses[b]) +
                                        "; masses must be positive and finite");
        const int m = numAxes[b];
        if (m < 0 || m > 3)
            throw std::invalid_argument("BodyData: " + which + " has " + std::to_string(m) +
                                        " axes; use 0 (free particle), 1, 2 or 3");
        for (int k = 0; k < 3; k++) {
            const double lambda = lambdas[3 * b + k];
            if (k < m ? !(lambda > 0) : lambda != 0.0)
                throw std::invalid_argument("BodyData: " + which +
                                            " needs lambdas positive on its dynamical axes and exactly 0 else");
        }
        if (siteStart[b + 1] <= siteStart[b])
            throw std::invalid_argument("BodyData: " + which + " has no sites; siteStart must increase");
        const double sum = lambdas[3 * b] + lambdas[3 * b + 1] + lambdas[3 * b + 2];
        for (int k = 0; k < 3; k++)
            inertia[3 * b + k] = sum - lambdas[3 * b + k];
        for (int s = siteStart[b]; s < siteStart[b + 1]; s++) {
            const double* x = &bodyCoordinates[3 * s];
            if (m == 2 && x[2] != 0.0)
                offPlane[b] = 1;
            radii[b] = std::fmax(radii[b], std::sqrt(x[0] * x[0] + x[1] * x[1] + x[2] * x[2]));
        }
    }
}

int BodyData::getDegreesOfFreedom() const {
    int total = 0;
    for (int m : numAxes)
        total += m == 0 ? 3 : (m == 1 ? 5 : 6);
    return total;
}

void BodyState::resize(int numBodies) {
    const std::size_t n = static_cast<std::size_t>(numBodies);
    centers.assign(3 * n, 0.0);
    momenta.assign(3 * n, 0.0);
    angular.assign(3 * n, 0.0);
    centerForces.assign(3 * n, 0.0);
    axes.assign(9 * n, 0.0);
    axisForces.assign(9 * n, 0.0);
    for (std::size_t b = 0; b < n; b++)
        for (int k = 0; k < 3; k++)
            axes[9 * b + 4 * k] = 1.0;
}

} // namespace OmmAxes
