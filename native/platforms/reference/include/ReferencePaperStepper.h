#ifndef OMM_AXES_REFERENCE_PAPER_STEPPER_H_
#define OMM_AXES_REFERENCE_PAPER_STEPPER_H_

/*
 * The paper scheme over all bodies for the plugin: the step sequence of PaperIntegrator::step
 * (native/core/PaperScheme.h: RK5 start steps of h0, Gear's history from their accelerations, then
 * predictor, forces, corrector, the section-4 correction), written again here on the plugin's side for two
 * things the core's serial driver does not offer: the loop over bodies on OpenMM's thread pool with the
 * positions written straight into the Context, and a state that a checkpoint saves and restores whole
 * (y, the Nordsieck history, the start's accelerations and the step counter), so that a run continues bit
 * for bit. The per-body work is the core's (lagrangianDerivative, gearPredict, gearSites, gearCorrect,
 * gearStartHistory, finishBody, gearAccept).
 */

#include "omm_axes/PaperScheme.h"
#include <functional>
#include <iosfwd>
#include <vector>

namespace OmmAxes {

class PaperStepper {
public:
    /** task(first, last) over ranges of bodies (the kernel's thread pool). */
    using BodyLoop = std::function<void(const std::function<void(int, int)>&)>;
    /** Place the sites (already written by body) and compute the forces, with virtual sites' rows cleared. */
    using ForceEvaluation = std::function<const double*()>;

    PaperStepper(const BodyData& bodies, double timestep, double startTimestep, int startSteps);
    /** A new start from y (24 per body): the Runge-Kutta start again. */
    void setState(const std::vector<double>& y);
    const std::vector<double>& getState() const {
        return y;
    }
    double getTimestep() const {
        return timestep;
    }
    /** h0 during the start, then h. */
    double getNextTimestep() const {
        return stepsTaken < startSteps ? startTimestep : timestep;
    }
    /**
     * One step (RK5 of h0 or Gear of h) and its correction; the sites go into `positions` (by particle) before
     * each force evaluation. Returns the reduced figures; on a diverged step the state is left as before.
     */
    FinishFigures step(const BodyLoop& loop, double* positions, const ForceEvaluation& forces);
    void save(std::ostream& stream) const;
    void load(std::istream& stream);

private:
    void derivative(const BodyLoop& loop, const std::vector<double>& state, double* positions,
                    const ForceEvaluation& forces, std::vector<double>& out);
    const BodyData& bodies;
    double timestep, startTimestep;
    int startSteps, stepsTaken;
    bool multistep;
    std::vector<double> y, history, raw, out, argument;
    std::vector<std::vector<double>> stages;
    std::vector<std::vector<double>> startAccelerations;  // 12 per body, oldest first
    std::vector<FinishFigures> figures;
};

} // namespace OmmAxes

#endif // OMM_AXES_REFERENCE_PAPER_STEPPER_H_
