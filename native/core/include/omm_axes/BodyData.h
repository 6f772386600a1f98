#ifndef OMM_AXES_BODY_DATA_H_
#define OMM_AXES_BODY_DATA_H_

/*
 * The rigid bodies of the principal-axis integrator and their state, as structures of arrays
 * (all double, MD units: nm, ps, dalton, kJ/mol), mirroring omm_axes.core.rigidbody.RigidBodySet
 * and the flat arrays the compiled kernels (omm_axes/core/kernels/_compiled.py) take.
 *
 * Body b owns the contiguous sites siteStart[b] .. siteStart[b + 1] - 1. Per body, with k = 0, 1, 2:
 *   masses[b]            total mass m (2.6a), massless sites excluded
 *   numAxes[b]           dynamical axes (lambda_k > 0): 0 free particle, 1 linear, 2 planar, 3 3-D
 *   lambdas[3 b + k]     second moments lambda_k = sum_i m_i x_ik^2 (2.10), decreasing, exact zeros
 *                        for non-dynamical axes
 *   inertia[3 b + k]     principal moments of inertia I_k = sum_{j != k} lambda_j (2.13)
 * Per site s:
 *   bodyCoordinates[3 s + k]  x_ik = (r_i - R).u_k (2.15); columns of non-dynamical axes are zero,
 *                        except x_i3 of massless sites off the plane of a planar body (TIP5P-like)
 *   siteMasses[s]        m_i, zero for massless (virtual) sites
 *   siteParticles[s]     index of the site's particle in the System
 *
 * The state, per body:
 *   centers[3 b + d]         R (nm)
 *   momenta[3 b + d]         P = m R-dot (dalton nm/ps)
 *   axes[9 b + 3 k + d]      the axes u_k as rows, right-handed and orthonormal
 *   angular[3 b + k]         body-frame spin angular momentum L_k = u_k.L (dalton nm^2/ps); zero
 *                            along a linear body's axis (k = 0) and for free particles
 *   centerForces[3 b + d]    F_R = sum_i f_i at (R, U) (kJ/mol/nm), eq. (3.8)
 *   axisForces[9 b + 3 k + d] F_k = sum_i x_ik f_i at (R, U) (kJ/mol), eq. (3.8)
 * A free particle keeps the identity as its axes.
 */

#include <vector>

namespace OmmAxes {

/** The kind of a body: the number of its dynamical axes. */
enum BodyKind { FreeParticle = 0, LinearBody = 1, PlanarBody = 2, SpatialBody = 3 };

/** The constant description of all bodies (structure of arrays, see the file comment). */
struct BodyData {
    std::vector<double> masses;
    std::vector<int> numAxes;
    std::vector<double> lambdas;
    std::vector<double> inertia;
    std::vector<int> siteStart;
    std::vector<double> bodyCoordinates;
    std::vector<double> siteMasses;
    std::vector<int> siteParticles;
    /** 1 for planar bodies with massless sites off their plane (x_i3 != 0): u_3 = u_1 x u_2 carries them. */
    std::vector<char> offPlane;
    /** The largest |x_i| of the body's sites (nm): the divergence check of a turn. */
    std::vector<double> radii;

    int getNumBodies() const {
        return static_cast<int>(masses.size());
    }
    int getNumSites() const {
        return static_cast<int>(siteMasses.size());
    }
    /**
     * Fill the derived arrays (inertia, offPlane, radii) from masses, numAxes, lambdas, siteStart,
     * bodyCoordinates and siteMasses, and check their sizes and values; throws std::invalid_argument
     * naming what is wrong. An empty siteParticles becomes the identity (site s is particle s).
     */
    void finalize();
    /** Degrees of freedom as the Python core counts them: 3 per free particle, 5 per linear body, 6 else. */
    int getDegreesOfFreedom() const;
};

/** The state of the splitting schemes (structure of arrays, see the file comment). */
struct BodyState {
    std::vector<double> centers;
    std::vector<double> momenta;
    std::vector<double> axes;
    std::vector<double> angular;
    std::vector<double> centerForces;
    std::vector<double> axisForces;

    /** Size every array for n bodies (zeros, identity axes). */
    void resize(int numBodies);
};

} // namespace OmmAxes

#endif // OMM_AXES_BODY_DATA_H_
