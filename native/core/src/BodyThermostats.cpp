#include "omm_axes/BodyThermostats.h"
#include <cmath>
#include <stdexcept>
#include <string>

namespace OmmAxes {

namespace {

constexpr std::uint64_t PhiloxM0 = 0xD2E7470EE14C6C93ULL;
constexpr std::uint64_t PhiloxM1 = 0xCA5A826395121157ULL;
constexpr std::uint64_t PhiloxW0 = 0x9E3779B97F4A7C15ULL;
constexpr std::uint64_t PhiloxW1 = 0xBB67AE8584CAA73BULL;
constexpr double TwoToMinus53 = 1.0 / 9007199254740992.0;
constexpr double TwoPi = 6.283185307179586;

/** The high and low words of the 128-bit product a b, in portable 32-bit halves. */
inline void mulhilo(std::uint64_t a, std::uint64_t b, std::uint64_t& hi, std::uint64_t& lo) {
    const std::uint64_t mask = 0xFFFFFFFFULL;
    const std::uint64_t a0 = a & mask, a1 = a >> 32, b0 = b & mask, b1 = b >> 32;
    const std::uint64_t p00 = a0 * b0, p01 = a0 * b1, p10 = a1 * b0, p11 = a1 * b1;
    const std::uint64_t middle = (p00 >> 32) + (p01 & mask) + (p10 & mask);
    lo = (middle << 32) | (p00 & mask);
    hi = p11 + (p01 >> 32) + (p10 >> 32) + (middle >> 32);
}

/** counter <- counter + 1 in the first word, with carry (numpy's philox4x64_next). */
inline void increment(std::uint64_t counter[4]) {
    for (int i = 0; i < 4; i++)
        if (++counter[i] != 0)
            break;
}

} // namespace

void philox4x64(const std::uint64_t counter[4], const std::uint64_t key[2], std::uint64_t out[4]) {
    std::uint64_t c[4] = {counter[0], counter[1], counter[2], counter[3]};
    std::uint64_t k0 = key[0], k1 = key[1];
    for (int round = 0; round < 10; round++) {
        if (round > 0) {
            k0 += PhiloxW0;
            k1 += PhiloxW1;
        }
        std::uint64_t hi0, lo0, hi1, lo1;
        mulhilo(PhiloxM0, c[0], hi0, lo0);
        mulhilo(PhiloxM1, c[2], hi1, lo1);
        const std::uint64_t next[4] = {hi1 ^ c[1] ^ k0, lo1, hi0 ^ c[3] ^ k1, lo0};
        for (int i = 0; i < 4; i++)
            c[i] = next[i];
    }
    for (int i = 0; i < 4; i++)
        out[i] = c[i];
}

double uniformFromWord(std::uint64_t word) {
    return static_cast<double>((word >> 11) + 1) * TwoToMinus53;
}

void boxMuller(std::uint64_t w1, std::uint64_t w2, double& z0, double& z1) {
    const double radius = std::sqrt(-2.0 * std::log(uniformFromWord(w1)));
    const double angle = TwoPi * (static_cast<double>(w2 >> 11) * TwoToMinus53);
    z0 = radius * std::cos(angle);
    z1 = radius * std::sin(angle);
}

void bodyNormals(std::uint64_t seed, std::uint64_t step, int body, double normals[6]) {
    const std::uint64_t key[2] = {seed, 0};
    std::uint64_t words[8];
    for (int j = 0; j < 2; j++) {
        // Block 2 b + j of the step's Langevin stream: counter (2 b + j + 1, step, 0, purpose).
        std::uint64_t counter[4] = {2 * static_cast<std::uint64_t>(body) + static_cast<std::uint64_t>(j), step, 0,
                                    LangevinPurpose};
        increment(counter);
        philox4x64(counter, key, words + 4 * j);
    }
    boxMuller(words[0], words[1], normals[0], normals[1]);
    boxMuller(words[2], words[3], normals[2], normals[3]);
    boxMuller(words[4], words[5], normals[4], normals[5]);
}

void ornsteinUhlenbeck(double mass, const double* inertia, double duration, double temperature, double friction,
                       double rotationalFriction, const double* normals, double* momentum, double* angular) {
    const double kt = Boltzmann * temperature;
    const double c = std::exp(-friction * duration);
    // 1 - c^2 by expm1, exact to the last bit for small gamma h.
    const double spread = std::sqrt(-std::expm1(-2.0 * friction * duration) * kt);
    const double scale = spread * std::sqrt(mass);
    for (int d = 0; d < 3; d++)
        momentum[d] = c * momentum[d] + scale * normals[d];
    const double cr = std::exp(-rotationalFriction * duration);
    const double spreadR = std::sqrt(-std::expm1(-2.0 * rotationalFriction * duration) * kt);
    for (int k = 0; k < 3; k++)
        angular[k] = inertia[k] > 0 ? cr * angular[k] + spreadR * std::sqrt(inertia[k]) * normals[3 + k] : 0.0;
}

KineticStream::KineticStream(std::uint64_t seed, std::uint64_t step, std::uint64_t purpose)
    : key{seed, 0}, counter{0, step, 0, purpose}, block{0, 0, 0, 0}, used(4), haveNormal(false), spareNormal(0.0) {
}

std::uint64_t KineticStream::nextWord() {
    if (used == 4) {
        increment(counter);
        philox4x64(counter, key, block);
        used = 0;
    }
    return block[used++];
}

double KineticStream::nextUniform() {
    return uniformFromWord(nextWord());
}

double KineticStream::nextNormal() {
    if (haveNormal) {
        haveNormal = false;
        return spareNormal;
    }
    const std::uint64_t w1 = nextWord();
    const std::uint64_t w2 = nextWord();
    double z0, z1;
    boxMuller(w1, w2, z0, z1);
    spareNormal = z1;
    haveNormal = true;
    return z0;
}

double KineticStream::nextGamma(double shape) {
    if (!(shape > 0))
        throw std::invalid_argument("nextGamma: the shape must be positive, got " + std::to_string(shape));
    if (shape < 1.0) {
        const double g = nextGamma(shape + 1.0);
        return g * std::pow(nextUniform(), 1.0 / shape);
    }
    // Marsaglia & Tsang, ACM TOMS 26, 363 (2000).
    const double d = shape - 1.0 / 3.0;
    const double c = 1.0 / std::sqrt(9.0 * d);
    while (true) {
        double x, v;
        do {
            x = nextNormal();
            v = 1.0 + c * x;
        } while (v <= 0.0);
        v = v * v * v;
        const double u = nextUniform();
        const double x2 = x * x;
        if (u < 1.0 - 0.0331 * x2 * x2)
            return d * v;
        if (std::log(u) < 0.5 * x2 + d * (1.0 - v + std::log(v)))
            return d * v;
    }
}

double rescaledKineticEnergy(double kinetic, double target, int degreesOfFreedom, double decay, KineticStream& stream) {
    const double first = stream.nextNormal();
    const double rest = degreesOfFreedom > 1 ? 2.0 * stream.nextGamma(0.5 * (degreesOfFreedom - 1)) : 0.0;
    const double perDof = target / degreesOfFreedom;
    return decay * kinetic + (1.0 - decay) * perDof * (first * first + rest) +
           2.0 * first * std::sqrt(decay * (1.0 - decay) * kinetic * perDof);
}

double csvrScale(double kinetic, double temperature, int degreesOfFreedom, double duration, double relaxationTime,
                 std::uint64_t seed, std::uint64_t step) {
    if (degreesOfFreedom < 1)
        throw std::invalid_argument("stochastic velocity rescaling needs at least one degree of freedom, got " +
                                    std::to_string(degreesOfFreedom));
    if (!(relaxationTime > 0))
        throw std::invalid_argument("the CSVR relaxation time must be positive (ps), got " +
                                    std::to_string(relaxationTime));
    if (kinetic <= 0)
        return 1.0;
    const double target = 0.5 * degreesOfFreedom * Boltzmann * temperature;
    const double decay = std::exp(-duration / relaxationTime);
    KineticStream stream(seed, step, CsvrPurpose);
    const double rescaled = rescaledKineticEnergy(kinetic, target, degreesOfFreedom, decay, stream);
    return std::sqrt(std::fmax(rescaled, 0.0) / kinetic);
}

void scaleMomenta(BodyState& state, int body, double alpha) {
    for (int d = 0; d < 3; d++) {
        state.momenta[3 * body + d] *= alpha;
        state.angular[3 * body + d] *= alpha;
    }
}

void langevinBody(const BodyData& bodies, BodyState& state, int body, double duration, double temperature,
                  double friction, double rotationalFriction, std::uint64_t seed, std::uint64_t step) {
    double normals[6];
    bodyNormals(seed, step, body, normals);
    ornsteinUhlenbeck(bodies.masses[body], &bodies.inertia[3 * body], duration, temperature, friction,
                      rotationalFriction, normals, &state.momenta[3 * body], &state.angular[3 * body]);
}

namespace {

/** B(h/2) A(h/2) of every body. */
void firstHalf(const BodyData& bodies, BodyState& state, double half) {
    for (int b = 0; b < bodies.getNumBodies(); b++) {
        splittingKick(bodies, state, b, half);
        splittingFreeFlow(bodies, state, b, half);
    }
}

/** A(h/2) of every body, the forces at the new positions, B(h/2). */
void secondHalf(const BodyData& bodies, BodyState& state, double half, const SiteForceFunction& siteForces) {
    for (int b = 0; b < bodies.getNumBodies(); b++)
        splittingFreeFlow(bodies, state, b, half);
    computeGeneralizedForces(bodies, state, siteForces);
    for (int b = 0; b < bodies.getNumBodies(); b++)
        splittingKick(bodies, state, b, half);
}

} // namespace

void langevinSplittingStep(const BodyData& bodies, BodyState& state, double timestep, double temperature,
                           double friction, double rotationalFriction, std::uint64_t seed, std::uint64_t step,
                           const SiteForceFunction& siteForces) {
    const double half = 0.5 * timestep;
    firstHalf(bodies, state, half);
    for (int b = 0; b < bodies.getNumBodies(); b++)
        langevinBody(bodies, state, b, timestep, temperature, friction, rotationalFriction, seed, step);
    secondHalf(bodies, state, half, siteForces);
}

void csvrSplittingStep(const BodyData& bodies, BodyState& state, double timestep, double temperature,
                       double relaxationTime, int degreesOfFreedom, std::uint64_t seed, std::uint64_t step,
                       const SiteForceFunction& siteForces) {
    const double half = 0.5 * timestep;
    firstHalf(bodies, state, half);
    const double alpha =
        csvrScale(kineticEnergy(bodies, state), temperature, degreesOfFreedom, timestep, relaxationTime, seed, step);
    for (int b = 0; b < bodies.getNumBodies(); b++)
        scaleMomenta(state, b, alpha);
    secondHalf(bodies, state, half, siteForces);
}

} // namespace OmmAxes
