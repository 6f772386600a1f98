#ifndef OMM_AXES_PAPER_SCHEME_H_
#define OMM_AXES_PAPER_SCHEME_H_

/*
 * The paper's scheme in the Lagrangian form (omm_axes/core/schemes/predictor_corrector.py, runge_kutta.py,
 * correction.py and the compiled kernels lagrangian_derivative, gear_predict_sites, gear_correct and
 * finish_step of omm_axes/core/kernels/_compiled.py): `startSteps` RK5 steps of h0, then Gear's
 * seventh-order predictor-corrector for y'' = a(q, v) at h, each step followed by the section-4 correction.
 *
 * Per body b (independent blocks, one thread per body is safe):
 *   y[24 b + ...]        the state (R 0..2, R-dot 3..5, U 6..14 rows u_k, U-dot 15..23)
 *   history[96 b + 12 j + c]  row j = 0..7 of Gear's Nordsieck history z_j = h^j q^(j) / j! of
 *                        q = (R 0..2, U 3..11): column c of the body
 * Units: nm, ps, dalton, kJ/mol.
 */

#include "omm_axes/BodyData.h"
#include "omm_axes/BodySteps.h"
#include <vector>

namespace OmmAxes {

/** Size of one body's block of the state y and of its Nordsieck history. */
constexpr int PaperStateSize = 24;
constexpr int GearOrder = 7;
constexpr int GearColumns = 12;
constexpr int GearHistorySize = (GearOrder + 1) * GearColumns;

/** Gear's corrector coefficients for order 7 (predictor_corrector.GEAR_SECOND_ORDER[7]). */
extern const double GearCorrector[GearOrder + 1];

/**
 * F_R (3.8) and the axis accelerations of one body, eqs. (3.11), (3.13)-(3.14) (_lagrangian_body):
 *   u_i-ddot = (F_i - sum_k mu_ik u_k) / lambda_i,
 *   mu_ik = cv_ik u_i-dot.u_k-dot + cfi_ik u_k.F_i + cfk_ik u_i.F_k,
 * cv_ik = 2 lambda_i lambda_k / (lambda_i + lambda_k), cfi_ik = lambda_k / (lambda_i + lambda_k),
 * cfk_ik = lambda_i / (lambda_i + lambda_k) for dynamical pairs, zero else; zero rows for non-dynamical axes.
 * The F_k are those of generalizedForces (the chain rule for sites off a planar body's plane included).
 */
void lagrangianBody(const BodyData& bodies, int body, const double* axes, const double* axesVelocity,
                    const double* siteForces, const int* index, double* centerForce, double* axisAcceleration);

/** f(y) of the Lagrangian form for one body: (R-dot, F_R / m, U-dot, U-ddot), from the forces at y's sites. */
void lagrangianDerivative(const BodyData& bodies, int body, const double* y, const double* siteForces, const int* index,
                          double* derivative);

/** The sites of one body at the positions of its state block y (R at 0, U at 6). */
void paperSites(const BodyData& bodies, int body, const double* y, double* sites, const int* index);

/** z <- P z, the Taylor shift by one step (Pascal matrix) of one body's history, as _shift for order 7. */
void gearPredict(double* history);

/** The sites of one body at its predicted history row 0 (R at 0, U at 3). */
void gearSites(const BodyData& bodies, int body, const double* history, double* sites, const int* index);

/**
 * Gear's correction of one body (gear_correct): with the predicted (q, v = z_1 / h) and the accelerations a
 * there, residual = h^2 a / 2 - z_2, y = (z_0 + l_0 residual, (z_1 + l_1 residual) / h), and every row
 * z_j += l_j residual.
 */
void gearCorrect(const BodyData& bodies, int body, double timestep, const double* siteForces, const int* index,
                 double* history, double* y);

/** After the correction of y: z_0 = q and z_1 = h v of the corrected state (GearPredictorCorrector.accept). */
void gearAccept(double timestep, const double* y, double* history);

/**
 * Gear's history from y_n and the accelerations a_n, a_{n-1}, ..., a_{n-5} (newest first, 6 x 12 per body)
 * at spacing h0 (GearPredictorCorrector.start_from_history): the polynomial of degree 7 with p(t_n) = q_n,
 * p'(t_n) = v_n and p''(t_{n-j}) = a_{n-j}, rescaled to the step h: z_0 = q, z_1 = h v,
 * z_j = c_{j-2} h0^2 / (j (j - 1)) (h / h0)^j with c the coefficients of a(s) through s = 0, -1, ..., -5.
 */
void gearStartHistory(double timestep, double startTimestep, const double* y, const double* accelerations,
                      double* history);

/**
 * The section-4 correction and completion of one body's raw state (finish_step in the Lagrangian form):
 * when `correct`, (4.1)-(4.2) u_i += sum_k Delta_ik u_k, Delta_ij = (delta_ij - u_i.u_j) / (|u_i|^2 + |u_j|^2),
 * repeated to RoundOffDeviation (at most 4 times), then (4.3)-(4.4) u_i-dot += sum_k eps_ik u_k,
 * eps_ij = -(u_i.u_j-dot + u_j.u_i-dot) / 2; then the completion of the non-dynamical rows (completeAxes).
 * `old` is the stored state before the step (for the figures).
 */
void finishBody(const BodyData& bodies, int body, const double* raw, const double* old, bool correct, double* out,
                FinishFigures& figures);

/**
 * The paper scheme over all bodies, serial, with a site-force callback: the reference driver of the per-body
 * functions above (the plugin runs the same sequence with its thread pool).
 */
class PaperIntegrator {
public:
    PaperIntegrator(const BodyData& bodies, double timestep, double startTimestep, int startSteps = 7,
                    bool correct = true);
    /** A new state (24 per body); the history restarts with the Runge-Kutta start. */
    void setState(const std::vector<double>& y);
    const std::vector<double>& getState() const {
        return y;
    }
    /** One step (an RK5 start step of h0, or a Gear step of h) and its correction; returns its figures. */
    FinishFigures step(const SiteForceFunction& siteForces);
    int getStepsTaken() const {
        return stepsTaken;
    }
    /** The size of the next step: h0 during the start, then h. */
    double getNextTimestep() const {
        return stepsTaken < startSteps ? startTimestep : timestep;
    }
    const std::vector<double>& getHistory() const {
        return history;
    }

private:
    void derivative(const std::vector<double>& state, const SiteForceFunction& siteForces, std::vector<double>& out);
    const BodyData& bodies;
    double timestep, startTimestep;
    int startSteps;
    bool correct;
    int stepsTaken;
    bool multistep;
    std::vector<double> y, history, sites, forces;
    std::vector<std::vector<double>> startAccelerations; // 12 per body, oldest first
};

} // namespace OmmAxes

#endif // OMM_AXES_PAPER_SCHEME_H_
