#include "omm_axes/BodySteps.h"
#include <algorithm>
#include <cmath>
#include <limits>

namespace OmmAxes {

const int RotorSequenceAxes[RotorSequenceLength] = {0, 1, 2, 1, 0};
const double RotorSequenceFractions[RotorSequenceLength] = {0.5, 0.5, 1.0, 0.5, 0.5};

namespace {

/** out = a x b (out may not alias a or b). */
inline void cross(const double* a, const double* b, double* out) {
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

inline double dot(const double* a, const double* b) {
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

inline int at(const int* index, int site) {
    return index == nullptr ? site : index[site];
}

/** The index of the coordinate axis least aligned with u (the first of equals, as np.argmin of |u_d|). */
inline int leastAligned(const double* u) {
    int best = 0;
    for (int d = 1; d < 3; d++)
        if (std::fabs(u[d]) < std::fabs(u[best]))
            best = d;
    return best;
}

/** Eigenvector of the largest eigenvalue of a symmetric 4 x 4 matrix (cyclic Jacobi rotations). */
void largestEigenvector(double a[4][4], double vector[4]) {
    double v[4][4] = {{1, 0, 0, 0}, {0, 1, 0, 0}, {0, 0, 1, 0}, {0, 0, 0, 1}};
    for (int sweep = 0; sweep < 50; sweep++) {
        double off = 0.0, scale = 0.0;
        for (int p = 0; p < 4; p++) {
            scale += a[p][p] * a[p][p];
            for (int q = p + 1; q < 4; q++)
                off += a[p][q] * a[p][q];
        }
        if (off <= 1e-36 * scale || off == 0.0)
            break;
        for (int p = 0; p < 3; p++)
            for (int q = p + 1; q < 4; q++) {
                if (a[p][q] == 0.0)
                    continue;
                const double theta = (a[q][q] - a[p][p]) / (2.0 * a[p][q]);
                const double t = (theta >= 0 ? 1.0 : -1.0) / (std::fabs(theta) + std::sqrt(theta * theta + 1.0));
                const double c = 1.0 / std::sqrt(t * t + 1.0);
                const double s = t * c;
                for (int k = 0; k < 4; k++) {
                    const double kp = a[k][p], kq = a[k][q];
                    a[k][p] = c * kp - s * kq;
                    a[k][q] = s * kp + c * kq;
                }
                for (int k = 0; k < 4; k++) {
                    const double pk = a[p][k], qk = a[q][k];
                    a[p][k] = c * pk - s * qk;
                    a[q][k] = s * pk + c * qk;
                }
                for (int k = 0; k < 4; k++) {
                    const double kp = v[k][p], kq = v[k][q];
                    v[k][p] = c * kp - s * kq;
                    v[k][q] = s * kp + c * kq;
                }
            }
    }
    int best = 0;
    for (int p = 1; p < 4; p++)
        if (a[p][p] > a[best][best])
            best = p;
    for (int k = 0; k < 4; k++)
        vector[k] = v[k][best];
}

} // namespace

// ---- geometry ------------------------------------------------------------------------------------

void sitePositions(const BodyData& bodies, int body, const double* center, const double* axes, double* sites,
                   const int* index) {
    double normal[3];
    const double* u3 = axes + 6;
    if (bodies.offPlane[body]) {
        cross(axes, axes + 3, normal);
        u3 = normal;
    }
    for (int s = bodies.siteStart[body]; s < bodies.siteStart[body + 1]; s++) {
        const double* x = &bodies.bodyCoordinates[3 * s];
        double* r = sites + 3 * at(index, s);
        for (int d = 0; d < 3; d++)
            r[d] = center[d] + (x[0] * axes[d] + x[1] * axes[3 + d] + x[2] * u3[d]);
    }
}

void siteVelocities(const BodyData& bodies, int body, const double* centerVelocity, const double* axesVelocity,
                    double* velocities, const int* index) {
    for (int s = bodies.siteStart[body]; s < bodies.siteStart[body + 1]; s++) {
        const double* x = &bodies.bodyCoordinates[3 * s];
        double* v = velocities + 3 * at(index, s);
        for (int d = 0; d < 3; d++)
            v[d] =
                centerVelocity[d] + (x[0] * axesVelocity[d] + x[1] * axesVelocity[3 + d] + x[2] * axesVelocity[6 + d]);
    }
}

void generalizedForces(const BodyData& bodies, int body, const double* axes, const double* siteForces, const int* index,
                       double* centerForce, double* axisForce) {
    for (int d = 0; d < 3; d++) {
        centerForce[d] = 0.0;
        for (int k = 0; k < 3; k++)
            axisForce[3 * k + d] = 0.0;
    }
    for (int s = bodies.siteStart[body]; s < bodies.siteStart[body + 1]; s++) {
        const double* x = &bodies.bodyCoordinates[3 * s];
        const double* f = siteForces + 3 * at(index, s);
        for (int d = 0; d < 3; d++) {
            centerForce[d] += f[d];
            for (int k = 0; k < 3; k++)
                axisForce[3 * k + d] += x[k] * f[d];
        }
    }
    if (bodies.offPlane[body]) {
        const double normalForce[3] = {axisForce[6], axisForce[7], axisForce[8]};
        double first[3], second[3];
        cross(axes + 3, normalForce, first);
        cross(normalForce, axes, second);
        for (int d = 0; d < 3; d++) {
            axisForce[d] += first[d];
            axisForce[3 + d] += second[d];
            axisForce[6 + d] = 0.0;
        }
    }
}

void torques(const double* axes, const double* axisForce, double* torque) {
    torque[0] = torque[1] = torque[2] = 0.0;
    for (int k = 0; k < 3; k++) {
        const double* u = axes + 3 * k;
        const double* f = axisForce + 3 * k;
        torque[0] += u[1] * f[2] - u[2] * f[1];
        torque[1] += u[2] * f[0] - u[0] * f[2];
        torque[2] += u[0] * f[1] - u[1] * f[0];
    }
}

double axesDeviation(int numAxes, const double* axes) {
    double worst = 0.0;
    for (int i = 0; i < numAxes; i++)
        for (int j = 0; j < numAxes; j++)
            worst = std::fmax(worst, std::fabs(dot(axes + 3 * i, axes + 3 * j) - (i == j ? 1.0 : 0.0)));
    return worst;
}

double correctAxesToRoundOff(int numAxes, double* axes, double& before) {
    const int m = numAxes;
    double gram[3][3];
    auto measure = [&]() {
        double worst = 0.0;
        for (int i = 0; i < m; i++)
            for (int j = 0; j < m; j++) {
                gram[i][j] = dot(axes + 3 * i, axes + 3 * j);
                worst = std::fmax(worst, std::fabs(gram[i][j] - (i == j ? 1.0 : 0.0)));
            }
        return worst;
    };
    before = measure();
    double after = before;
    if (m == 0)
        return after;
    for (int iteration = 0; iteration < 4; iteration++) {
        // (4.2) Delta_ij = (delta_ij - u_i.u_j) / (|u_i|^2 + |u_j|^2); (4.1) u_i += sum_k Delta_ik u_k.
        double delta[3][3];
        for (int i = 0; i < m; i++)
            for (int j = 0; j < m; j++)
                delta[i][j] = ((i == j ? 1.0 : 0.0) - gram[i][j]) / (gram[i][i] + gram[j][j]);
        double corrected[9];
        for (int i = 0; i < m; i++)
            for (int d = 0; d < 3; d++) {
                double total = delta[i][0] * axes[d];
                for (int k = 1; k < m; k++)
                    total += delta[i][k] * axes[3 * k + d];
                corrected[3 * i + d] = axes[3 * i + d] + total;
            }
        for (int j = 0; j < 3 * m; j++)
            axes[j] = corrected[j];
        after = measure();
        if (after <= RoundOffDeviation)
            break;
    }
    return after;
}

void linearFrame(double* axes) {
    const int best = leastAligned(axes);
    const double along = axes[best];
    for (int d = 0; d < 3; d++)
        axes[3 + d] = (d == best ? 1.0 : 0.0) - along * axes[d];
    const double size = std::sqrt(axes[3] * axes[3] + axes[4] * axes[4] + axes[5] * axes[5]);
    for (int d = 0; d < 3; d++)
        axes[3 + d] /= size;
    cross(axes, axes + 3, axes + 6);
}

void completeAxes(int numAxes, double* axes, double* axesVelocity) {
    if (numAxes == 2) {
        cross(axes, axes + 3, axes + 6);
        if (axesVelocity != nullptr) {
            double first[3], second[3];
            cross(axesVelocity, axes + 3, first);
            cross(axes, axesVelocity + 3, second);
            for (int d = 0; d < 3; d++)
                axesVelocity[6 + d] = first[d] + second[d];
        }
    }
    else if (numAxes == 1) {
        double* u0 = axes;
        double u1[3];
        const double along = dot(axes + 3, u0);
        for (int d = 0; d < 3; d++)
            u1[d] = axes[3 + d] - along * u0[d];
        if (!(std::sqrt(dot(u1, u1)) > 0.5)) {
            const int best = leastAligned(u0);
            const double fallback = u0[best];
            for (int d = 0; d < 3; d++)
                u1[d] = (d == best ? 1.0 : 0.0) - fallback * u0[d];
        }
        const double size = std::sqrt(dot(u1, u1));
        for (int d = 0; d < 3; d++)
            axes[3 + d] = u1[d] / size;
        cross(u0, axes + 3, axes + 6);
        if (axesVelocity != nullptr) {
            double omega[3];
            cross(u0, axesVelocity, omega);
            cross(omega, axes + 3, axesVelocity + 3);
            cross(omega, axes + 6, axesVelocity + 6);
        }
    }
    else if (numAxes == 0) {
        for (int j = 0; j < 9; j++) {
            axes[j] = (j % 4 == 0) ? 1.0 : 0.0;
            if (axesVelocity != nullptr)
                axesVelocity[j] = 0.0;
        }
    }
}

// ---- velocities and angular momenta -------------------------------------------------------------

void angularMomentaFromVelocities(int numAxes, const double* lambdas, const double* axes, const double* axesVelocity,
                                  double* angular) {
    double spin[3] = {0.0, 0.0, 0.0};
    for (int k = 0; k < numAxes; k++) {
        double c[3];
        cross(axes + 3 * k, axesVelocity + 3 * k, c);
        for (int d = 0; d < 3; d++)
            spin[d] += lambdas[k] * c[d];
    }
    for (int j = 0; j < 3; j++)
        angular[j] = dot(axes + 3 * j, spin);
    if (numAxes == 1)
        angular[0] = 0.0;
}

void velocitiesFromAngularMomenta(const double* inertia, const double* axes, const double* angular,
                                  double* axesVelocity) {
    double omega[3] = {0.0, 0.0, 0.0};
    for (int j = 0; j < 3; j++) {
        const double rate = inertia[j] > 0 ? angular[j] / inertia[j] : 0.0;
        for (int d = 0; d < 3; d++)
            omega[d] += rate * axes[3 * j + d];
    }
    for (int k = 0; k < 3; k++)
        cross(omega, axes + 3 * k, axesVelocity + 3 * k);
}

void spaceAngularMomenta(const double* axes, const double* angular, double* space) {
    for (int d = 0; d < 3; d++)
        space[d] = angular[0] * axes[d] + angular[1] * axes[3 + d] + angular[2] * axes[6 + d];
}

double rotationalKineticEnergy(const double* inertia, const double* angular) {
    double energy = 0.0;
    for (int k = 0; k < 3; k++)
        if (inertia[k] > 0)
            energy += angular[k] * angular[k] / (2.0 * inertia[k]);
    return energy;
}

double kineticEnergy(double mass, const double* inertia, const double* momentum, const double* angular) {
    return 0.5 * dot(momentum, momentum) / mass + rotationalKineticEnergy(inertia, angular);
}

// ---- the sub-flows ---------------------------------------------------------------------------------

void kick(int numAxes, const double* axes, const double* centerForce, const double* axisForce, double duration,
          double* momentum, double* angular) {
    for (int d = 0; d < 3; d++)
        momentum[d] += duration * centerForce[d];
    double tau[3];
    torques(axes, axisForce, tau);
    for (int j = 0; j < 3; j++)
        angular[j] += duration * dot(axes + 3 * j, tau);
    if (numAxes == 1)
        angular[0] = 0.0;
    else if (numAxes == 0)
        angular[0] = angular[1] = angular[2] = 0.0;
}

void translate(double mass, const double* momentum, double duration, double* center) {
    for (int d = 0; d < 3; d++)
        center[d] = center[d] + duration * momentum[d] / mass;
}

void principalAxisRotation(const double* inertia, int axis, double duration, double* axes, double* angular) {
    const int i = (axis + 1) % 3;
    const int j = (axis + 2) % 3;
    const double angle = duration * angular[axis] / inertia[axis];
    // sin(angle) and 1 - cos(angle) from one sine/cosine pair of angle/2 (no cancellation for small angles).
    const double sinHalf = std::sin(0.5 * angle), cosHalf = std::cos(0.5 * angle);
    const double s = 2.0 * sinHalf * cosHalf;
    const double v = 2.0 * (sinHalf * sinHalf);
    for (int d = 0; d < 3; d++) {
        const double ui = axes[3 * i + d];
        const double uj = axes[3 * j + d];
        axes[3 * i + d] = ui + (s * uj - v * ui);
        axes[3 * j + d] = uj - (s * ui + v * uj);
    }
    const double li = angular[i];
    const double lj = angular[j];
    angular[i] = li + (s * lj - v * li);
    angular[j] = lj - (s * li + v * lj);
}

void linearRotorRotation(double lambda, const double* angular, double duration, double* axes) {
    const double size = std::hypot(angular[1], angular[2]);
    const double a = size > 0 ? angular[1] / size : 0.0;
    const double c = size > 0 ? angular[2] / size : 0.0;
    const double angle = duration * size / lambda;
    const double sinHalf = std::sin(0.5 * angle), cosHalf = std::cos(0.5 * angle);
    const double s = 2.0 * sinHalf * cosHalf;
    const double v = 2.0 * (sinHalf * sinHalf);
    const double increment[3][3] = {
        {-v, s * c, -s * a}, {-s * c, -v * c * c, v * a * c}, {s * a, v * a * c, -v * a * a}};
    double rotated[9];
    for (int k = 0; k < 3; k++)
        for (int d = 0; d < 3; d++) {
            double total = 0.0;
            for (int q = 0; q < 3; q++)
                total += increment[k][q] * axes[3 * q + d];
            rotated[3 * k + d] = axes[3 * k + d] + total;
        }
    for (int j = 0; j < 9; j++)
        axes[j] = rotated[j];
}

void rotorFlow(int numAxes, const double* inertia, const double* lambdas, double duration, double* axes,
               double* angular) {
    if (numAxes >= 2) {
        for (int r = 0; r < RotorSequenceLength; r++)
            principalAxisRotation(inertia, RotorSequenceAxes[r], RotorSequenceFractions[r] * duration, axes, angular);
    }
    else if (numAxes == 1)
        linearRotorRotation(lambdas[0], angular, duration, axes);
}

// ---- one body of a BodyState ---------------------------------------------------------------------

void splittingKick(const BodyData& bodies, BodyState& state, int body, double duration) {
    kick(bodies.numAxes[body], &state.axes[9 * body], &state.centerForces[3 * body], &state.axisForces[9 * body],
         duration, &state.momenta[3 * body], &state.angular[3 * body]);
}

void splittingFreeFlow(const BodyData& bodies, BodyState& state, int body, double duration) {
    translate(bodies.masses[body], &state.momenta[3 * body], duration, &state.centers[3 * body]);
    rotorFlow(bodies.numAxes[body], &bodies.inertia[3 * body], &bodies.lambdas[3 * body], duration,
              &state.axes[9 * body], &state.angular[3 * body]);
}

void splittingSites(const BodyData& bodies, const BodyState& state, int body, double* sites, const int* index) {
    sitePositions(bodies, body, &state.centers[3 * body], &state.axes[9 * body], sites, index);
}

void splittingSiteVelocities(const BodyData& bodies, const BodyState& state, int body, double* velocities,
                             const int* index) {
    momentumSiteVelocities(bodies, state, body, &state.momenta[3 * body], &state.angular[3 * body], velocities, index);
}

void momentumSiteVelocities(const BodyData& bodies, const BodyState& state, int body, const double* momentum,
                            const double* angular, double* velocities, const int* index) {
    double centerVelocity[3], axesVelocity[9];
    for (int d = 0; d < 3; d++)
        centerVelocity[d] = momentum[d] / bodies.masses[body];
    velocitiesFromAngularMomenta(&bodies.inertia[3 * body], &state.axes[9 * body], angular, axesVelocity);
    siteVelocities(bodies, body, centerVelocity, axesVelocity, velocities, index);
}

void halfStepMomenta(const BodyData& bodies, const BodyState& state, int body, double halfStep, double* momentum,
                     double* angular) {
    std::copy_n(&state.momenta[3 * body], 3, momentum);
    std::copy_n(&state.angular[3 * body], 3, angular);
    kick(bodies.numAxes[body], &state.axes[9 * body], &state.centerForces[3 * body], &state.axisForces[9 * body],
         -halfStep, momentum, angular);
}

void splittingForces(const BodyData& bodies, BodyState& state, int body, const double* siteForces, const int* index) {
    generalizedForces(bodies, body, &state.axes[9 * body], siteForces, index, &state.centerForces[3 * body],
                      &state.axisForces[9 * body]);
}

void projectSiteState(const BodyData& bodies, int body, const double* positions, const double* velocities,
                      const int* index, BodyState& state) {
    const int first = bodies.siteStart[body];
    const int last = bodies.siteStart[body + 1];
    const double mass = bodies.masses[body];
    double* center = &state.centers[3 * body];
    double* axes = &state.axes[9 * body];
    double* momentum = &state.momenta[3 * body];
    double* angular = &state.angular[3 * body];
    double weighted[3] = {0.0, 0.0, 0.0};
    for (int s = first; s < last; s++)
        for (int d = 0; d < 3; d++)
            weighted[d] += bodies.siteMasses[s] * positions[3 * at(index, s) + d];
    for (int d = 0; d < 3; d++)
        center[d] = weighted[d] / mass;
    const int m = bodies.numAxes[body];
    if (m == 0) {
        completeAxes(0, axes, nullptr);
    }
    else {
        // S_ab = sum_i m_i x_ia d_ib; Horn's quaternion of the rotation Q with d_i ~ Q x_i is the leading
        // eigenvector of the symmetric 4 x 4 matrix N(S); Q maximises tr(Q^T sum_i m_i d_i x_i^T).
        double S[3][3] = {{0.0, 0.0, 0.0}, {0.0, 0.0, 0.0}, {0.0, 0.0, 0.0}};
        for (int s = first; s < last; s++) {
            const double w = bodies.siteMasses[s];
            const double* x = &bodies.bodyCoordinates[3 * s];
            const double* r = positions + 3 * at(index, s);
            for (int a = 0; a < 3; a++)
                for (int b = 0; b < 3; b++)
                    S[a][b] += w * x[a] * (r[b] - center[b]);
        }
        double N[4][4] = {{S[0][0] + S[1][1] + S[2][2], S[1][2] - S[2][1], S[2][0] - S[0][2], S[0][1] - S[1][0]},
                          {S[1][2] - S[2][1], S[0][0] - S[1][1] - S[2][2], S[0][1] + S[1][0], S[2][0] + S[0][2]},
                          {S[2][0] - S[0][2], S[0][1] + S[1][0], -S[0][0] + S[1][1] - S[2][2], S[1][2] + S[2][1]},
                          {S[0][1] - S[1][0], S[2][0] + S[0][2], S[1][2] + S[2][1], -S[0][0] - S[1][1] + S[2][2]}};
        double q[4];
        largestEigenvector(N, q);
        const double norm = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
        const double w = q[0] / norm, x = q[1] / norm, y = q[2] / norm, z = q[3] / norm;
        const double Q[3][3] = {{w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)},
                                {2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)},
                                {2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z}};
        // axes = Q^T: row k is u_k, the image of the k-th body axis.
        for (int k = 0; k < 3; k++)
            for (int d = 0; d < 3; d++)
                axes[3 * k + d] = Q[d][k];
        if (m == 1)
            linearFrame(axes);
    }
    for (int d = 0; d < 3; d++)
        momentum[d] = 0.0;
    angular[0] = angular[1] = angular[2] = 0.0;
    if (velocities == nullptr)
        return;
    double centerVelocity[3] = {0.0, 0.0, 0.0};
    for (int s = first; s < last; s++)
        for (int d = 0; d < 3; d++)
            centerVelocity[d] += bodies.siteMasses[s] * velocities[3 * at(index, s) + d];
    for (int d = 0; d < 3; d++) {
        centerVelocity[d] /= mass;
        momentum[d] = centerVelocity[d] * mass;
    }
    if (m == 0)
        return;
    double spin[3] = {0.0, 0.0, 0.0};
    for (int s = first; s < last; s++) {
        const double w = bodies.siteMasses[s];
        const double* x = &bodies.bodyCoordinates[3 * s];
        const double* v = velocities + 3 * at(index, s);
        double relative[3], moving[3], c[3];
        for (int d = 0; d < 3; d++) {
            relative[d] = x[0] * axes[d] + x[1] * axes[3 + d] + x[2] * axes[6 + d];
            moving[d] = v[d] - centerVelocity[d];
        }
        cross(relative, moving, c);
        for (int d = 0; d < 3; d++)
            spin[d] += w * c[d];
    }
    for (int j = 0; j < 3; j++)
        angular[j] = bodies.inertia[3 * body + j] > 0 ? dot(axes + 3 * j, spin) : 0.0;
}

void rebuildLinearFrame(const BodyData& bodies, BodyState& state, int body) {
    if (bodies.numAxes[body] != 1)
        return;
    double* axes = &state.axes[9 * body];
    double* angular = &state.angular[3 * body];
    double space[3];
    spaceAngularMomenta(axes, angular, space);
    linearFrame(axes);
    for (int j = 0; j < 3; j++)
        angular[j] = dot(axes + 3 * j, space);
    angular[0] = 0.0;
}

double correctSplittingAxes(const BodyData& bodies, BodyState& state, int body) {
    const int m = bodies.numAxes[body];
    double* axes = &state.axes[9 * body];
    double* angular = &state.angular[3 * body];
    double space[3];
    spaceAngularMomenta(axes, angular, space);
    double before;
    correctAxesToRoundOff(m, axes, before);
    completeAxes(m, axes, nullptr);
    if (m == 1) {
        for (int j = 0; j < 3; j++)
            angular[j] = dot(axes + 3 * j, space);
        angular[0] = 0.0;
    }
    return before;
}

double kineticEnergy(const BodyData& bodies, const BodyState& state) {
    double total = 0.0;
    for (int b = 0; b < bodies.getNumBodies(); b++)
        total += kineticEnergy(bodies.masses[b], &bodies.inertia[3 * b], &state.momenta[3 * b], &state.angular[3 * b]);
    return total;
}

// ---- divergence checks ----------------------------------------------------------------------------

void combineFigures(FinishFigures& total, const FinishFigures& body) {
    total.finite = total.finite && body.finite;
    total.finiteOut = total.finiteOut && body.finiteOut;
    total.moved = std::fmax(total.moved, body.moved);
    total.turned = std::fmax(total.turned, body.turned);
    total.before = std::fmax(total.before, body.before);
    total.after = std::fmax(total.after, body.after);
}

FinishFigures splittingFigures(const BodyData& bodies, const BodyState& old, const BodyState& state, int body) {
    FinishFigures figures;
    const int m = bodies.numAxes[body];
    double change = 0.0;
    for (int d = 0; d < 3; d++) {
        const double values[3] = {state.centers[3 * body + d], state.momenta[3 * body + d],
                                  state.angular[3 * body + d]};
        for (double x : values)
            figures.finite = figures.finite && std::fabs(x) <= std::numeric_limits<double>::max();
        figures.moved = std::fmax(figures.moved, std::fabs(state.centers[3 * body + d] - old.centers[3 * body + d]));
    }
    for (int j = 0; j < 9; j++) {
        const double u = state.axes[9 * body + j];
        figures.finite = figures.finite && std::fabs(u) <= std::numeric_limits<double>::max();
        if (j < 3 * m) {
            const double delta = u - old.axes[9 * body + j];
            change += delta * delta;
        }
    }
    figures.turned = bodies.radii[body] * std::sqrt(change);
    figures.before = figures.after = axesDeviation(m, &state.axes[9 * body]);
    figures.finiteOut = figures.finite;
    return figures;
}

bool diverged(const FinishFigures& total) {
    return !total.finite || !total.finiteOut || !(total.moved + total.turned <= MaxStepDisplacement) ||
           !(total.before <= MaxDeviationBeforeCorrection);
}

// ---- whole steps ---------------------------------------------------------------------------------

void computeGeneralizedForces(const BodyData& bodies, BodyState& state, const SiteForceFunction& siteForces) {
    const int n = bodies.getNumBodies();
    std::vector<double> sites(3 * static_cast<std::size_t>(bodies.getNumSites()));
    std::vector<double> forces(sites.size(), 0.0);
    for (int b = 0; b < n; b++)
        splittingSites(bodies, state, b, sites.data(), nullptr);
    siteForces(sites, forces);
    for (int b = 0; b < n; b++)
        splittingForces(bodies, state, b, forces.data(), nullptr);
}

void splittingStep(const BodyData& bodies, BodyState& state, double timestep, const SiteForceFunction& siteForces) {
    const double half = 0.5 * timestep;
    for (int b = 0; b < bodies.getNumBodies(); b++) {
        splittingKick(bodies, state, b, half);
        splittingFreeFlow(bodies, state, b, timestep);
    }
    computeGeneralizedForces(bodies, state, siteForces);
    for (int b = 0; b < bodies.getNumBodies(); b++)
        splittingKick(bodies, state, b, half);
}

} // namespace OmmAxes
