#ifndef OMM_AXES_CORE_TEST_FORCES_H_
#define OMM_AXES_CORE_TEST_FORCES_H_

/*
 * The test force of the core's tests, written the same way in tests/native/test_core_against_python.py:
 * every site i is tethered to the origin and every pair of sites of different bodies interacts by a
 * Gaussian,
 *     V = sum_i k |r_i|^2 / 2 + sum_{i < j, b(i) != b(j)} A exp(-|r_i - r_j|^2 / (2 w^2)),
 *     f_i = -k r_i + sum_{j, b(j) != b(i)} (A / w^2) exp(-|r_ij|^2 / (2 w^2)) r_ij,   r_ij = r_i - r_j.
 */

#include "omm_axes/BodyData.h"
#include <cmath>
#include <vector>

namespace OmmAxes {

class TestForce {
public:
    TestForce(const BodyData& bodies, double tether, double amplitude, double width)
        : tether(tether), amplitude(amplitude), width(width) {
        for (int b = 0; b < bodies.getNumBodies(); b++)
            for (int s = bodies.siteStart[b]; s < bodies.siteStart[b + 1]; s++)
                siteBody.push_back(b);
    }
    double energy(const std::vector<double>& sites) const {
        const int n = static_cast<int>(siteBody.size());
        double total = 0.0;
        for (int i = 0; i < n; i++) {
            const double* r = &sites[3 * i];
            total += 0.5 * tether * (r[0] * r[0] + r[1] * r[1] + r[2] * r[2]);
            for (int j = i + 1; j < n && amplitude != 0.0; j++)
                if (siteBody[j] != siteBody[i])
                    total += amplitude * std::exp(-squaredDistance(sites, i, j) / (2.0 * width * width));
        }
        return total;
    }
    void forces(const std::vector<double>& sites, std::vector<double>& forces) const {
        const int n = static_cast<int>(siteBody.size());
        for (int i = 0; i < n; i++)
            for (int d = 0; d < 3; d++)
                forces[3 * i + d] = -tether * sites[3 * i + d];
        for (int i = 0; i < n && amplitude != 0.0; i++)
            for (int j = i + 1; j < n; j++) {
                if (siteBody[j] == siteBody[i])
                    continue;
                const double scale =
                    amplitude / (width * width) * std::exp(-squaredDistance(sites, i, j) / (2.0 * width * width));
                for (int d = 0; d < 3; d++) {
                    const double f = scale * (sites[3 * i + d] - sites[3 * j + d]);
                    forces[3 * i + d] += f;
                    forces[3 * j + d] -= f;
                }
            }
    }

private:
    static double squaredDistance(const std::vector<double>& sites, int i, int j) {
        double total = 0.0;
        for (int d = 0; d < 3; d++) {
            const double x = sites[3 * i + d] - sites[3 * j + d];
            total += x * x;
        }
        return total;
    }
    double tether, amplitude, width;
    std::vector<int> siteBody;
};

} // namespace OmmAxes

#endif // OMM_AXES_CORE_TEST_FORCES_H_
