#include "omm_axes/PaperScheme.h"
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>
#include <utility>

namespace OmmAxes {

const double GearCorrector[GearOrder + 1] = {1925.0 / 14112.0, 19087.0 / 30240.0, 1.0,         137.0 / 180.0,
                                             5.0 / 16.0,       17.0 / 240.0,      1.0 / 120.0, 1.0 / 2520.0};

namespace {

constexpr double Largest = std::numeric_limits<double>::max();

/** False exactly for NaN and infinities. */
inline bool finite(double x) {
    return std::fabs(x) <= Largest;
}

/** Butcher's six-stage fifth-order tableau (runge_kutta.RK5), rows of a and the weights b. */
const double Rk5A[6][5] = {{0, 0, 0, 0, 0},
                           {1.0 / 4.0, 0, 0, 0, 0},
                           {1.0 / 8.0, 1.0 / 8.0, 0, 0, 0},
                           {0.0, -1.0 / 2.0, 1.0, 0, 0},
                           {3.0 / 16.0, 0.0, 0.0, 9.0 / 16.0, 0},
                           {-3.0 / 7.0, 2.0 / 7.0, 12.0 / 7.0, -12.0 / 7.0, 8.0 / 7.0}};
const double Rk5B[6] = {7.0 / 90.0, 0.0, 32.0 / 90.0, 12.0 / 90.0, 32.0 / 90.0, 7.0 / 90.0};

/** The multiplier coefficients of the pair (i, k) of one body (equations.multiplier_coefficients). */
inline void pairCoefficients(const double* lambdas, int numAxes, int i, int k, double& velocity, double& forceOfI,
                             double& forceOfK) {
    if (i < numAxes && k < numAxes) {
        const double inverseTotal = 1.0 / (lambdas[i] + lambdas[k]);
        velocity = 2.0 * lambdas[i] * lambdas[k] * inverseTotal;
        forceOfI = lambdas[k] * inverseTotal;
        forceOfK = lambdas[i] * inverseTotal;
    }
    else
        velocity = forceOfI = forceOfK = 0.0;
}

inline double rowDot(const double* a, int i, const double* b, int j) {
    return a[3 * i] * b[3 * j] + a[3 * i + 1] * b[3 * j + 1] + a[3 * i + 2] * b[3 * j + 2];
}

} // namespace

void lagrangianBody(const BodyData& bodies, int body, const double* axes, const double* axesVelocity,
                    const double* siteForces, const int* index, double* centerForce, double* axisAcceleration) {
    double force[9];
    generalizedForces(bodies, body, axes, siteForces, index, centerForce, force);
    const int m = bodies.numAxes[body];
    const double* lambdas = &bodies.lambdas[3 * body];
    double mu[3][3];
    for (int i = 0; i < 3; i++)
        for (int k = 0; k < 3; k++) {
            double cv, cfi, cfk;
            pairCoefficients(lambdas, m, i, k, cv, cfi, cfk);
            // mu_ik = cv_ik u_i-dot.u_k-dot + cfi_ik u_k.F_i + cfk_ik u_i.F_k  (3.13)
            mu[i][k] = cv * rowDot(axesVelocity, i, axesVelocity, k) + cfi * rowDot(axes, k, force, i) +
                       cfk * rowDot(axes, i, force, k);
        }
    for (int i = 0; i < 3; i++) {
        const double inverse = i < m ? 1.0 / lambdas[i] : 0.0;
        for (int d = 0; d < 3; d++)
            axisAcceleration[3 * i + d] =
                (force[3 * i + d] - (mu[i][0] * axes[d] + mu[i][1] * axes[3 + d] + mu[i][2] * axes[6 + d])) * inverse;
    }
}

void lagrangianDerivative(const BodyData& bodies, int body, const double* y, const double* siteForces, const int* index,
                          double* derivative) {
    double centerForce[3];
    lagrangianBody(bodies, body, y + 6, y + 15, siteForces, index, centerForce, derivative + 15);
    for (int d = 0; d < 3; d++) {
        derivative[d] = y[3 + d];
        derivative[3 + d] = centerForce[d] / bodies.masses[body];
    }
    for (int j = 0; j < 9; j++)
        derivative[6 + j] = y[15 + j];
}

void paperSites(const BodyData& bodies, int body, const double* y, double* sites, const int* index) {
    sitePositions(bodies, body, y, y + 6, sites, index);
}

void gearPredict(double* history) {
    for (int c = 0; c < GearColumns; c++)
        for (int k = 0; k < GearOrder; k++)
            for (int j = GearOrder - 1; j >= k; j--)
                history[GearColumns * j + c] += history[GearColumns * (j + 1) + c];
}

void gearSites(const BodyData& bodies, int body, const double* history, double* sites, const int* index) {
    sitePositions(bodies, body, history, history + 3, sites, index);
}

void gearCorrect(const BodyData& bodies, int body, double timestep, const double* siteForces, const int* index,
                 double* history, double* y) {
    const double h = timestep;
    const double half = 0.5 * h * h;
    double velocity[9], centerForce[3], acceleration[9];
    for (int j = 0; j < 9; j++)
        velocity[j] = history[GearColumns + 3 + j] / h;
    lagrangianBody(bodies, body, history + 3, velocity, siteForces, index, centerForce, acceleration);
    const double l0 = GearCorrector[0], l1 = GearCorrector[1];
    double residuals[GearColumns];
    for (int d = 0; d < 3; d++) {
        const double residual = half * (centerForce[d] / bodies.masses[body]) - history[2 * GearColumns + d];
        residuals[d] = residual;
        y[d] = history[d] + l0 * residual;
        y[3 + d] = (history[GearColumns + d] + l1 * residual) / h;
    }
    for (int j = 0; j < 9; j++) {
        const int c = 3 + j;
        const double residual = half * acceleration[j] - history[2 * GearColumns + c];
        residuals[c] = residual;
        y[6 + j] = history[c] + l0 * residual;
        y[15 + j] = (history[GearColumns + c] + l1 * residual) / h;
    }
    for (int row = 0; row <= GearOrder; row++)
        for (int c = 0; c < GearColumns; c++)
            history[GearColumns * row + c] += GearCorrector[row] * residuals[c];
}

void gearAccept(double timestep, const double* y, double* history) {
    for (int d = 0; d < 3; d++) {
        history[d] = y[d];
        history[GearColumns + d] = y[3 + d] * timestep;
    }
    for (int j = 0; j < 9; j++) {
        history[3 + j] = y[6 + j];
        history[GearColumns + 3 + j] = y[15 + j] * timestep;
    }
}

void gearStartHistory(double timestep, double startTimestep, const double* y, const double* accelerations,
                      double* history) {
    constexpr int n = GearOrder - 1;
    // Solve V c = a, V_im = s_i^m with s_i = -i: Gaussian elimination with partial pivoting (as LAPACK's gesv).
    double matrix[n][n], rhs[n][GearColumns];
    for (int i = 0; i < n; i++) {
        double power = 1.0;
        for (int m = 0; m < n; m++) {
            matrix[i][m] = power;
            power *= -static_cast<double>(i);
        }
        for (int c = 0; c < GearColumns; c++)
            rhs[i][c] = accelerations[GearColumns * i + c];
    }
    for (int col = 0; col < n; col++) {
        int pivot = col;
        for (int r = col + 1; r < n; r++)
            if (std::fabs(matrix[r][col]) > std::fabs(matrix[pivot][col]))
                pivot = r;
        if (pivot != col) {
            for (int m = 0; m < n; m++)
                std::swap(matrix[col][m], matrix[pivot][m]);
            for (int c = 0; c < GearColumns; c++)
                std::swap(rhs[col][c], rhs[pivot][c]);
        }
        for (int r = col + 1; r < n; r++) {
            const double factor = matrix[r][col] / matrix[col][col];
            for (int m = col; m < n; m++)
                matrix[r][m] -= factor * matrix[col][m];
            for (int c = 0; c < GearColumns; c++)
                rhs[r][c] -= factor * rhs[col][c];
        }
    }
    for (int r = n - 1; r >= 0; r--)
        for (int c = 0; c < GearColumns; c++) {
            double value = rhs[r][c];
            for (int m = r + 1; m < n; m++)
                value -= matrix[r][m] * rhs[m][c];
            rhs[r][c] = value / matrix[r][r];
        }
    const double ratio = timestep / startTimestep;
    for (int d = 0; d < 3; d++) {
        history[d] = y[d];
        history[GearColumns + d] = timestep * y[3 + d];
    }
    for (int j = 0; j < 9; j++) {
        history[3 + j] = y[6 + j];
        history[GearColumns + 3 + j] = timestep * y[15 + j];
    }
    for (int j = 2; j <= GearOrder; j++) {
        const double scale =
            startTimestep * startTimestep / static_cast<double>(j * (j - 1)) * std::pow(ratio, static_cast<double>(j));
        for (int c = 0; c < GearColumns; c++)
            history[GearColumns * j + c] = rhs[j - 2][c] * scale;
    }
}

void finishBody(const BodyData& bodies, int body, const double* raw, const double* old, bool correct, double* out,
                FinishFigures& figures) {
    figures = FinishFigures();
    for (int d = 0; d < 6; d++) {
        figures.finite = figures.finite && finite(raw[d]);
        out[d] = raw[d];
    }
    for (int d = 0; d < 3; d++)
        figures.moved = std::fmax(figures.moved, std::fabs(raw[d] - old[d]));
    const int m = bodies.numAxes[body];
    double u[9], v[9];
    double change = 0.0;
    for (int j = 0; j < 9; j++) {
        u[j] = raw[6 + j];
        v[j] = raw[15 + j];
        figures.finite = figures.finite && finite(u[j]) && finite(v[j]);
        if (j < 3 * m) {
            const double delta = u[j] - old[6 + j];
            change += delta * delta;
        }
    }
    figures.turned = bodies.radii[body] * std::sqrt(change);
    if (correct && m > 0) {
        figures.after = correctAxesToRoundOff(m, u, figures.before);
        // (4.3)-(4.4): eps_ij = -(u_i.u_j-dot + u_j.u_i-dot) / 2, u_i-dot += sum_k eps_ik u_k.
        double eps[3][3];
        for (int i = 0; i < m; i++)
            for (int j = 0; j < m; j++) {
                if (m == 1)
                    eps[i][j] =
                        -0.5 * (u[3 * i] * v[3 * j] + u[3 * i + 1] * v[3 * j + 1] + u[3 * i + 2] * v[3 * j + 2] +
                                u[3 * j] * v[3 * i] + u[3 * j + 1] * v[3 * i + 1] + u[3 * j + 2] * v[3 * i + 2]);
                else if (i == j)
                    eps[i][j] = -rowDot(u, i, v, i);
                else
                    eps[i][j] = -0.5 * (rowDot(u, i, v, j) + rowDot(u, j, v, i));
            }
        double velocity[9];
        for (int i = 0; i < m; i++)
            for (int d = 0; d < 3; d++) {
                double total = eps[i][0] * u[d];
                for (int k = 1; k < m; k++)
                    total += eps[i][k] * u[3 * k + d];
                velocity[3 * i + d] = v[3 * i + d] + total;
            }
        for (int j = 0; j < 3 * m; j++)
            v[j] = velocity[j];
    }
    else {
        figures.before = axesDeviation(m, u);
        figures.after = figures.before;
    }
    completeAxes(m, u, v);
    for (int j = 0; j < 9; j++) {
        out[6 + j] = u[j];
        out[15 + j] = v[j];
    }
    for (int j = 0; j < PaperStateSize; j++)
        figures.finiteOut = figures.finiteOut && finite(out[j]);
}

PaperIntegrator::PaperIntegrator(const BodyData& bodies, double timestep, double startTimestep, int startSteps,
                                 bool correct)
    : bodies(bodies), timestep(timestep), startTimestep(startTimestep), startSteps(startSteps), correct(correct),
      stepsTaken(0), multistep(false) {
    if (startSteps < GearOrder - 2)
        throw std::invalid_argument("start_steps must be at least " + std::to_string(GearOrder - 2) +
                                    " to fill the order-7 history, got " + std::to_string(startSteps));
    const std::size_t n = static_cast<std::size_t>(bodies.getNumBodies());
    y.assign(PaperStateSize * n, 0.0);
    history.assign(GearHistorySize * n, 0.0);
    sites.assign(3 * static_cast<std::size_t>(bodies.getNumSites()), 0.0);
    forces.assign(sites.size(), 0.0);
}

void PaperIntegrator::setState(const std::vector<double>& state) {
    if (state.size() != y.size())
        throw std::invalid_argument("the paper state needs 24 values per body, got " + std::to_string(state.size()));
    y = state;
    stepsTaken = 0;
    multistep = false;
    startAccelerations.clear();
}

void PaperIntegrator::derivative(const std::vector<double>& state, const SiteForceFunction& siteForces,
                                 std::vector<double>& out) {
    const int n = bodies.getNumBodies();
    for (int b = 0; b < n; b++)
        paperSites(bodies, b, &state[PaperStateSize * b], sites.data(), nullptr);
    siteForces(sites, forces);
    out.resize(state.size());
    for (int b = 0; b < n; b++)
        lagrangianDerivative(bodies, b, &state[PaperStateSize * b], forces.data(), nullptr, &out[PaperStateSize * b]);
}

namespace {

/** What Gear's start keeps of f(y): the accelerations (F_R / m, U-ddot), 12 per body. */
std::vector<double> accelerationsOf(const std::vector<double>& derivative) {
    const std::size_t n = derivative.size() / PaperStateSize;
    std::vector<double> kept(GearColumns * n);
    for (std::size_t b = 0; b < n; b++) {
        for (int d = 0; d < 3; d++)
            kept[GearColumns * b + d] = derivative[PaperStateSize * b + 3 + d];
        for (int j = 0; j < 9; j++)
            kept[GearColumns * b + 3 + j] = derivative[PaperStateSize * b + 15 + j];
    }
    return kept;
}

} // namespace

FinishFigures PaperIntegrator::step(const SiteForceFunction& siteForces) {
    const int n = bodies.getNumBodies();
    std::vector<double> raw(y.size());
    if (stepsTaken < startSteps) {
        const double h = startTimestep;
        std::vector<std::vector<double>> stages(6);
        std::vector<double> argument(y.size());
        for (int r = 0; r < 6; r++) {
            argument = y;
            for (int s = 0; s < r; s++) {
                const double coefficient = Rk5A[r][s];
                if (coefficient != 0.0) {
                    const double scaled = h * coefficient;
                    for (std::size_t i = 0; i < argument.size(); i++)
                        argument[i] += scaled * stages[s][i];
                }
            }
            derivative(argument, siteForces, stages[r]);
        }
        raw = y;
        for (int s = 0; s < 6; s++)
            if (Rk5B[s] != 0.0) {
                const double scaled = h * Rk5B[s];
                for (std::size_t i = 0; i < raw.size(); i++)
                    raw[i] += scaled * stages[s][i];
            }
        startAccelerations.push_back(accelerationsOf(stages[0]));
    }
    else {
        if (!multistep) {
            std::vector<double> now;
            derivative(y, siteForces, now);
            std::vector<std::vector<double>> newest{accelerationsOf(now)};
            for (auto it = startAccelerations.rbegin(); it != startAccelerations.rend(); ++it)
                newest.push_back(*it);
            std::vector<double> block((GearOrder - 1) * GearColumns);
            for (int b = 0; b < n; b++) {
                for (int j = 0; j < GearOrder - 1; j++)
                    for (int c = 0; c < GearColumns; c++)
                        block[GearColumns * j + c] = newest[j][GearColumns * b + c];
                gearStartHistory(timestep, startTimestep, &y[PaperStateSize * b], block.data(),
                                 &history[GearHistorySize * b]);
            }
            startAccelerations.clear();
            multistep = true;
        }
        for (int b = 0; b < n; b++) {
            gearPredict(&history[GearHistorySize * b]);
            gearSites(bodies, b, &history[GearHistorySize * b], sites.data(), nullptr);
        }
        siteForces(sites, forces);
        for (int b = 0; b < n; b++)
            gearCorrect(bodies, b, timestep, forces.data(), nullptr, &history[GearHistorySize * b],
                        &raw[PaperStateSize * b]);
    }
    std::vector<double> out(y.size());
    FinishFigures total;
    for (int b = 0; b < n; b++) {
        FinishFigures figures;
        finishBody(bodies, b, &raw[PaperStateSize * b], &y[PaperStateSize * b], correct, &out[PaperStateSize * b],
                   figures);
        combineFigures(total, figures);
    }
    if (multistep)
        for (int b = 0; b < n; b++)
            gearAccept(timestep, &out[PaperStateSize * b], &history[GearHistorySize * b]);
    y = out;
    stepsTaken++;
    return total;
}

} // namespace OmmAxes
