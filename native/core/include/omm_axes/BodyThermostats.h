#ifndef OMM_AXES_BODY_THERMOSTATS_H_
#define OMM_AXES_BODY_THERMOSTATS_H_

/*
 * The thermostat factor O(h) of the BAOAB splitting (omm_axes/core/thermostats.py):
 *     B(h/2) A(h/2) O(h) A(h/2) B(h/2).
 *
 * Random numbers: counter-based Philox4x64-10 (Salmon et al. 2011), bit for bit the generator of
 * numpy.random.Philox (key = seed, the counter's first word advanced before each block), so that NumPy can
 * draw the same raw words with Philox(key=seed, counter=[0, step, 0, purpose]).random_raw(...). A step's
 * draws are addressed, not sequential: block j of step `step` for `purpose` is the Philox output for the
 * counter (j + 1, step, 0, purpose). Normals come from the raw words by Box-Muller (bodyNormals), so no
 * generator state exists and a run restored at step n draws exactly what one that went on would.
 *   Langevin (purpose 0): body b takes blocks 2 b and 2 b + 1 (raw words 8 b .. 8 b + 7); words 0..5 give
 *     six normals, translation x, y, z then rotation L_1, L_2, L_3; words 6, 7 are not used.
 *   CSVR (purpose 1): one sequential stream of raw words from block 0 (KineticStream).
 */

#include "omm_axes/BodyData.h"
#include "omm_axes/BodySteps.h"
#include <cstdint>

namespace OmmAxes {

/** k_B in kJ/mol/K (omm_axes.units.BOLTZMANN). */
constexpr double Boltzmann = 0.00831446261815324;

/** The purposes (fourth counter word) of the thermostats' draws. */
constexpr std::uint64_t LangevinPurpose = 0;
constexpr std::uint64_t CsvrPurpose = 1;

/** One Philox4x64-10 block: out = Philox_key(counter), Random123's philox4x64_R(10, counter, key). */
void philox4x64(const std::uint64_t counter[4], const std::uint64_t key[2], std::uint64_t out[4]);

/** A double in (0, 1] from the top 53 bits of a raw word: ((w >> 11) + 1) * 2^-53. */
double uniformFromWord(std::uint64_t word);

/**
 * Two standard normals from two raw words by Box-Muller: r = sqrt(-2 ln u1), z0 = r cos(2 pi u2),
 * z1 = r sin(2 pi u2), with u1 = uniformFromWord(w1) in (0, 1] and u2 = (w2 >> 11) * 2^-53 in [0, 1).
 */
void boxMuller(std::uint64_t w1, std::uint64_t w2, double& z0, double& z1);

/** The six normals of body b in step `step` (Langevin layout in the file comment). */
void bodyNormals(std::uint64_t seed, std::uint64_t step, int body, double normals[6]);

/**
 * Exact Ornstein-Uhlenbeck flow (5)-(6) of thermostats.ornstein_uhlenbeck for one body and a time h:
 *   P <- c P + sqrt((1 - c^2) m kT) xi,  c = exp(-gamma h),
 *   L_k <- c_r L_k + sqrt((1 - c_r^2) I_k kT) xi_k,  c_r = exp(-gamma_r h),  (I_k > 0; else L_k = 0),
 * 1 - c^2 = -expm1(-2 gamma h). normals: xi (3) then xi_k (3).
 */
void ornsteinUhlenbeck(double mass, const double* inertia, double duration, double temperature, double friction,
                       double rotationalFriction, const double* normals, double* momentum, double* angular);

/** A sequential reader of raw words of one step and purpose, block by block. */
class KineticStream {
public:
    KineticStream(std::uint64_t seed, std::uint64_t step, std::uint64_t purpose = CsvrPurpose);
    std::uint64_t nextWord();
    /** Uniform in (0, 1]. */
    double nextUniform();
    /** Standard normal, Box-Muller pairs (the second of a pair is kept for the next call). */
    double nextNormal();
    /** Gamma(shape, 1) by Marsaglia & Tsang (2000); shape < 1 by the boost u^(1 / shape). shape > 0. */
    double nextGamma(double shape);

private:
    std::uint64_t key[2];
    std::uint64_t counter[4];
    std::uint64_t block[4];
    int used;
    bool haveNormal;
    double spareNormal;
};

/**
 * K' of Bussi's exact step (8) (thermostats.rescaled_kinetic_energy):
 *   K' = c K + (1 - c) (K_bar / N_f) (R_1^2 + S) + 2 R_1 sqrt(c (1 - c) K K_bar / N_f),
 * R_1 = stream.nextNormal(), S = 2 stream.nextGamma((N_f - 1) / 2) (0 for N_f = 1).
 */
double rescaledKineticEnergy(double kinetic, double target, int degreesOfFreedom, double decay, KineticStream& stream);

/**
 * The CSVR factor alpha = sqrt(K' / K) for the step (1 where K <= 0: a system at rest stays at rest),
 * K' from rescaledKineticEnergy with K_bar = N_f k_B T / 2, c = exp(-h / tau) and the step's CSVR stream.
 */
double csvrScale(double kinetic, double temperature, int degreesOfFreedom, double duration, double relaxationTime,
                 std::uint64_t seed, std::uint64_t step);

/** Multiply P and L of body b by alpha. */
void scaleMomenta(BodyState& state, int body, double alpha);

/** The Langevin O(h) of body b in step `step`: bodyNormals then ornsteinUhlenbeck on the state's P and L. */
void langevinBody(const BodyData& bodies, BodyState& state, int body, double duration, double temperature,
                  double friction, double rotationalFriction, std::uint64_t seed, std::uint64_t step);

/**
 * One step (1) of thermostats.thermostatted_step with the Langevin O: B(h/2) A(h/2) O(h) A(h/2) B(h/2), one
 * call of siteForces; `step` is the counter of the step's draws.
 */
void langevinSplittingStep(const BodyData& bodies, BodyState& state, double timestep, double temperature,
                           double friction, double rotationalFriction, std::uint64_t seed, std::uint64_t step,
                           const SiteForceFunction& siteForces);

/** One step (1) with the CSVR O (global rescaling by csvrScale over all bodies), one call of siteForces. */
void csvrSplittingStep(const BodyData& bodies, BodyState& state, double timestep, double temperature,
                       double relaxationTime, int degreesOfFreedom, std::uint64_t seed, std::uint64_t step,
                       const SiteForceFunction& siteForces);

} // namespace OmmAxes

#endif // OMM_AXES_BODY_THERMOSTATS_H_
