#ifndef OMM_AXES_BODY_STEPS_H_
#define OMM_AXES_BODY_STEPS_H_

/*
 * The per-body steps of the splitting scheme (omm_axes/core/splitting.py and the compiled kernels of
 * omm_axes/core/kernels/_compiled.py), one body per call. Each function reads and writes only the
 * arrays of the body it is given (pointers to that body's blocks of the structure-of-arrays layout of
 * BodyData.h: axes point at 9 doubles, rows u_k; centre, momentum and angular momentum at 3), so calls
 * for different bodies are independent and may run on different threads.
 *
 * Site arrays (positions, velocities, forces) are (x, y, z) triples; with index == nullptr site s is at
 * 3 s, otherwise at 3 index[s] (index = BodyData::siteParticles.data() addresses the particles of the
 * System directly, e.g. a std::vector<OpenMM::Vec3> through &v[0][0]).
 *
 * Units: nm, ps, dalton, kJ/mol.
 */

#include "omm_axes/BodyData.h"
#include <functional>
#include <vector>

namespace OmmAxes {

/** The free-rotor composition (axis index, fraction of the step), as splitting.ROTOR_SEQUENCE. */
constexpr int RotorSequenceLength = 5;
extern const int RotorSequenceAxes[RotorSequenceLength];
extern const double RotorSequenceFractions[RotorSequenceLength];

// ---- geometry ------------------------------------------------------------------------------------

/**
 * Site positions r_i = R + sum_k x_ik u_k (2.14) of one body. For a planar body with massless sites off
 * its plane (BodyData::offPlane) u_3 is taken as u_1 x u_2, as RigidBodySet.site_positions does.
 */
void sitePositions(const BodyData& bodies, int body, const double* center, const double* axes, double* sites,
                   const int* index);

/** Site velocities v_i = R-dot + sum_k x_ik u_k-dot of one body; axesVelocity holds all three (completed) rows. */
void siteVelocities(const BodyData& bodies, int body, const double* centerVelocity, const double* axesVelocity,
                    double* velocities, const int* index);

/**
 * Generalized forces (3.8) of one body: F_R = sum_i f_i, F_k = sum_i x_ik f_i. For a planar body with
 * massless sites off its plane, F_3 is passed to the dynamical axes by the chain rule through
 * u_3 = u_1 x u_2: F_1 += u_2 x F_3, F_2 += F_3 x u_1, F_3 = 0 (RigidBodySet.generalized_forces).
 */
void generalizedForces(const BodyData& bodies, int body, const double* axes, const double* siteForces, const int* index,
                       double* centerForce, double* axisForce);

/** Torque about the centre, tau = sum_k u_k x F_k = sum_i (r_i - R) x f_i (splitting eq. (3)). */
void torques(const double* axes, const double* axisForce, double* torque);

/**
 * Rebuild the non-dynamical axes (and their rates when axesVelocity is not null) from the dynamical ones,
 * as correction.complete_axes: planar u_3 = u_1 x u_2, u_3-dot = u_1-dot x u_2 + u_1 x u_2-dot; linear
 * u_2 = old u_2 orthogonalised to u_1 (the coordinate axis least aligned with u_1 when that is lost),
 * u_3 = u_1 x u_2, rates omega x u_k with omega = u_1 x u_1-dot; free particles the identity at rest.
 */
void completeAxes(int numAxes, double* axes, double* axesVelocity);

/** The paper correction stops below this deviation (correction.ROUND_OFF_DEVIATION). */
constexpr double RoundOffDeviation = 1e-15;

/** max_ij |u_i.u_j - delta_ij| over the first numAxes (dynamical) rows. */
double axesDeviation(int numAxes, const double* axes);

/**
 * The section-4 position correction of the dynamical rows in place (correction.correct_axes_to_round_off):
 * u_i += sum_k Delta_ik u_k with Delta_ij = (delta_ij - u_i.u_j) / (|u_i|^2 + |u_j|^2) (4.1)-(4.2), repeated
 * until the deviation is at most RoundOffDeviation (at most 4 times). `before` receives the deviation on
 * entry; returns the one left.
 */
double correctAxesToRoundOff(int numAxes, double* axes, double& before);

/** A linear body's frame from u_1 alone (splitting_state): u_2 from the coordinate axis least aligned with u_1. */
void linearFrame(double* axes);

// ---- velocities and angular momenta -------------------------------------------------------------

/**
 * Body-frame spin angular momentum L_j = u_j . sum_k lambda_k u_k x u_k-dot (splitting eqs. (1)-(2));
 * only the dynamical rows are used, L_1 = 0 for a linear body, L = 0 for a free particle.
 */
void angularMomentaFromVelocities(int numAxes, const double* lambdas, const double* axes, const double* axesVelocity,
                                  double* angular);

/** Axis velocities u_k-dot = omega x u_k, omega = sum_j (L_j / I_j) u_j (zero where I_j = 0), all rows. */
void velocitiesFromAngularMomenta(const double* inertia, const double* axes, const double* angular,
                                  double* axesVelocity);

/** Spin angular momentum in the space frame, L = sum_j L_j u_j. */
void spaceAngularMomenta(const double* axes, const double* angular, double* space);

/** Kinetic energy |P|^2 / (2 m) + sum_{I_k > 0} L_k^2 / (2 I_k) of one body (kJ/mol). */
double kineticEnergy(double mass, const double* inertia, const double* momentum, const double* angular);

/** The rotational part sum_{I_k > 0} L_k^2 / (2 I_k) alone (kJ/mol). */
double rotationalKineticEnergy(const double* inertia, const double* angular);

// ---- the sub-flows ---------------------------------------------------------------------------------

/**
 * Exact flow of the potential for a time t at fixed (R, U): P += t F_R, L_j += t u_j.tau with
 * tau = sum_k u_k x F_k; L_1 stays zero for a linear body, L = 0 for a free particle (splitting.kick).
 */
void kick(int numAxes, const double* axes, const double* centerForce, const double* axisForce, double duration,
          double* momentum, double* angular);

/** Free translation R += t P / m (splitting.translate). */
void translate(double mass, const double* momentum, double duration, double* center);

/**
 * Exact flow of H_k = L_k^2 / (2 I_k) for a time t: the frame turns about u_k by phi = t L_k / I_k; with
 * (k, i, j) cyclic, u_i <- u_i + (s u_j - v u_i), u_j <- u_j - (s u_i + v u_j), s = sin phi,
 * v = 2 sin^2(phi / 2) = 1 - cos phi, and L_i, L_j alike (splitting.principal_axis_rotation). I_k > 0.
 */
void principalAxisRotation(const double* inertia, int axis, double duration, double* axes, double* angular);

/**
 * Exact free flow of a linear body: the frame turns about L by t |L| / lambda_1 (Rodrigues); in the body
 * frame, with n = (0, a, c) = L / |L|, the rows take the increment (B^T - I) U with
 * B^T = I - s [n]_x - v (I - n n^T) (splitting.linear_rotor_rotation). The L_j do not change.
 */
void linearRotorRotation(double lambda, const double* angular, double duration, double* axes);

/**
 * Free-rotor flow for a time t (splitting.rotor_flow): the rotations of the rotor sequence for 3-D and
 * planar bodies, the linear rotor rotation for linear ones, nothing for free particles.
 */
void rotorFlow(int numAxes, const double* inertia, const double* lambdas, double duration, double* axes,
               double* angular);

// ---- one body of a BodyState ---------------------------------------------------------------------

/** kick() of body b of the state with its stored forces. */
void splittingKick(const BodyData& bodies, BodyState& state, int body, double duration);

/** The free flow of body b (rotor_translation_flow): translate() then rotorFlow(). */
void splittingFreeFlow(const BodyData& bodies, BodyState& state, int body, double duration);

/** Site positions of body b at the state's (R, U). */
void splittingSites(const BodyData& bodies, const BodyState& state, int body, double* sites, const int* index);

/** Site velocities of body b: R-dot = P / m, u_k-dot from L (velocitiesFromAngularMomenta). */
void splittingSiteVelocities(const BodyData& bodies, const BodyState& state, int body, double* velocities,
                             const int* index);

/** splittingSiteVelocities of the momenta given (P, L_j in the frame of the state's axes) at the state's axes. */
void momentumSiteVelocities(const BodyData& bodies, const BodyState& state, int body, const double* momentum,
                            const double* angular, double* velocities, const int* index);

/**
 * The half-step momenta of body b (thermostatted.py eq. (1), half_step_momenta): P' = P - (h/2) F_R,
 * L'_k = L_k - (h/2) u_k.tau with the state's forces, into momentum and angular; halfStep = h/2. The
 * state is not changed (kick of a copy).
 */
void halfStepMomenta(const BodyData& bodies, const BodyState& state, int body, double halfStep, double* momentum,
                     double* angular);

/** The state's generalized forces of body b from the site forces at its sites. */
void splittingForces(const BodyData& bodies, BodyState& state, int body, const double* siteForces, const int* index);

/**
 * The state of body b from site positions and velocities: the mass-weighted least-squares rigid motion
 * (RigidBodySet.project_site_state): R the centre of mass; the axes from the proper rotation Q that
 * minimises sum_i m_i |r_i - R - Q x_i|^2; P = m R-dot with R-dot the centre-of-mass velocity;
 * L_j = u_j . sum_i m_i d_i x (v_i - R-dot), d_i = sum_k x_ik u_k, zero where I_j = 0. A free particle
 * gets the identity axes. Massless sites take no part. velocities may be null (at rest).
 */
void projectSiteState(const BodyData& bodies, int body, const double* positions, const double* velocities,
                      const int* index, BodyState& state);

/**
 * The start of a step as the Python scheme takes it (SplittingScheme._state, kernels splitting_state): a linear
 * body's frame rebuilt from u_1 alone (linearFrame) and its L_j re-expressed in that frame, L in space kept;
 * other bodies are left as they are.
 */
void rebuildLinearFrame(const BodyData& bodies, BodyState& state, int body);

/**
 * What the Python dynamics does to a splitting step's result before the next: the position correction
 * (correctAxesToRoundOff) and the completion of the non-dynamical rows (completeAxes; a linear body's L_j
 * re-expressed in its new frame). Returns the deviation before the correction.
 */
double correctSplittingAxes(const BodyData& bodies, BodyState& state, int body);

/** Total kinetic energy of the state (kJ/mol). */
double kineticEnergy(const BodyData& bodies, const BodyState& state);

// ---- divergence checks ----------------------------------------------------------------------------

/** The limits of AxisDynamics' divergence checks (omm_axes.core.dynamics). */
constexpr double MaxStepDisplacement = 0.1;           // nm: a site's largest move in one step
constexpr double MaxDeviationBeforeCorrection = 1e-2; // max |u_i.u_j - delta_ij| of a raw step

/** What a step did to one body (finish_step's figures, before the reduction over bodies). */
struct FinishFigures {
    bool finite = true;    // every entry of raw finite
    double moved = 0.0;    // largest |R - R_old| component (nm)
    double turned = 0.0;   // radius * ||change of the dynamical rows|| (nm)
    double before = 0.0;   // max |u_i.u_j - delta_ij| of the raw dynamical axes
    double after = 0.0;    // the same after the correction
    bool finiteOut = true; // every entry of out finite
};

/** The reduction of FinishFigures over bodies: finite flags and, or the maxima. */
void combineFigures(FinishFigures& total, const FinishFigures& body);

/**
 * The figures of a splitting step of body b, from its state before (`old`) and after (`state`): every entry
 * finite, the largest |R - R_old| component, radius * ||change of the dynamical rows of U||, and the deviation
 * of the axes (before = after: the correction is left to correctSplittingAxes). A step has diverged (as
 * AxisDynamics._check_step judges) when not finite, when moved + turned (maxima over bodies) exceeds
 * MaxStepDisplacement, or when the deviation exceeds MaxDeviationBeforeCorrection.
 */
FinishFigures splittingFigures(const BodyData& bodies, const BodyState& old, const BodyState& state, int body);

/** Whether reduced figures (of either scheme) say the step diverged: the rules of splittingFigures, or out not finite.
 */
bool diverged(const FinishFigures& total);

// ---- whole steps over all bodies (serial; the plugin loops over bodies with its thread pool) -----

/**
 * Site forces at site positions: sites and forces are (3 * number of sites) arrays in site order. Returns
 * nothing; must fill forces completely.
 */
using SiteForceFunction = std::function<void(const std::vector<double>& sites, std::vector<double>& forces)>;

/** The generalized forces of every body at the state's (R, U): one call of siteForces. */
void computeGeneralizedForces(const BodyData& bodies, BodyState& state, const SiteForceFunction& siteForces);

/**
 * One step K(h/2) [translation(h), rotor flow(h)] K(h/2) of the NVE splitting (splitting.splitting_step),
 * the second kick with the forces at the new positions, which are stored for the next step: one call of
 * siteForces. The state's forces must be those at its (R, U) on entry.
 */
void splittingStep(const BodyData& bodies, BodyState& state, double timestep, const SiteForceFunction& siteForces);

} // namespace OmmAxes

#endif // OMM_AXES_BODY_STEPS_H_
