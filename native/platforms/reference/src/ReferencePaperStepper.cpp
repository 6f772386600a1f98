#include "ReferencePaperStepper.h"
#include "openmm/OpenMMException.h"
#include <cstdint>
#include <istream>
#include <ostream>

namespace OmmAxes {

namespace {

/** Butcher's six-stage fifth-order tableau (omm_axes/core/schemes/runge_kutta.py RK5), as the core uses it. */
const double Rk5A[6][5] = {{0, 0, 0, 0, 0},
                           {1.0 / 4.0, 0, 0, 0, 0},
                           {1.0 / 8.0, 1.0 / 8.0, 0, 0, 0},
                           {0.0, -1.0 / 2.0, 1.0, 0, 0},
                           {3.0 / 16.0, 0.0, 0.0, 9.0 / 16.0, 0},
                           {-3.0 / 7.0, 2.0 / 7.0, 12.0 / 7.0, -12.0 / 7.0, 8.0 / 7.0}};
const double Rk5B[6] = {7.0 / 90.0, 0.0, 32.0 / 90.0, 12.0 / 90.0, 32.0 / 90.0, 7.0 / 90.0};

/** What Gear's start keeps of f(y) of body b: the accelerations (F_R / m, U-ddot), 12 values. */
void keepAccelerations(const double* derivative, double* kept) {
    for (int d = 0; d < 3; d++)
        kept[d] = derivative[3 + d];
    for (int j = 0; j < 9; j++)
        kept[3 + j] = derivative[15 + j];
}

void writeDoubles(std::ostream& stream, const std::vector<double>& values) {
    const std::uint64_t size = values.size();
    stream.write(reinterpret_cast<const char*>(&size), sizeof(size));
    stream.write(reinterpret_cast<const char*>(values.data()), sizeof(double) * size);
}

void readDoubles(std::istream& stream, std::vector<double>& values, std::size_t expected) {
    std::uint64_t size = 0;
    stream.read(reinterpret_cast<char*>(&size), sizeof(size));
    if (!stream || size != expected)
        throw OpenMM::OpenMMException("AxisIntegrator: the checkpoint's paper-scheme state does not fit these bodies");
    values.resize(size);
    stream.read(reinterpret_cast<char*>(values.data()), sizeof(double) * size);
}

} // namespace

PaperStepper::PaperStepper(const BodyData& bodies, double timestep, double startTimestep, int startSteps)
    : bodies(bodies), timestep(timestep), startTimestep(startTimestep), startSteps(startSteps), stepsTaken(0),
      multistep(false) {
    const std::size_t n = static_cast<std::size_t>(bodies.getNumBodies());
    y.assign(PaperStateSize * n, 0.0);
    history.assign(GearHistorySize * n, 0.0);
    raw = out = argument = y;
    stages.assign(6, y);
    figures.resize(n);
}

void PaperStepper::setState(const std::vector<double>& state) {
    y = state;
    stepsTaken = 0;
    multistep = false;
    startAccelerations.clear();
}

void PaperStepper::derivative(const BodyLoop& loop, const std::vector<double>& state, double* positions,
                              const ForceEvaluation& forces, std::vector<double>& result) {
    const int* index = bodies.siteParticles.data();
    loop([&](int first, int last) {
        for (int b = first; b < last; b++)
            paperSites(bodies, b, &state[PaperStateSize * b], positions, index);
    });
    const double* siteForces = forces();
    loop([&](int first, int last) {
        for (int b = first; b < last; b++)
            lagrangianDerivative(bodies, b, &state[PaperStateSize * b], siteForces, index,
                                 &result[PaperStateSize * b]);
    });
}

FinishFigures PaperStepper::step(const BodyLoop& loop, double* positions, const ForceEvaluation& forces) {
    const int n = bodies.getNumBodies();
    const std::size_t size = y.size();
    const int* index = bodies.siteParticles.data();
    std::vector<double> savedHistory;
    if (stepsTaken < startSteps) {
        const double h = startTimestep;
        for (int r = 0; r < 6; r++) {
            loop([&](int first, int last) {
                for (std::size_t i = PaperStateSize * first; i < PaperStateSize * static_cast<std::size_t>(last); i++) {
                    double value = y[i];
                    for (int s = 0; s < r; s++)
                        if (Rk5A[r][s] != 0.0)
                            value += h * Rk5A[r][s] * stages[s][i];
                    argument[i] = value;
                }
            });
            derivative(loop, argument, positions, forces, stages[r]);
        }
        loop([&](int first, int last) {
            for (std::size_t i = PaperStateSize * first; i < PaperStateSize * static_cast<std::size_t>(last); i++) {
                double value = y[i];
                for (int s = 0; s < 6; s++)
                    if (Rk5B[s] != 0.0)
                        value += h * Rk5B[s] * stages[s][i];
                raw[i] = value;
            }
        });
        std::vector<double> kept(GearColumns * static_cast<std::size_t>(n));
        for (int b = 0; b < n; b++)
            keepAccelerations(&stages[0][PaperStateSize * b], &kept[GearColumns * b]);
        startAccelerations.push_back(std::move(kept));
    }
    else {
        savedHistory = history;
        if (!multistep) {
            std::vector<double> now(size);
            derivative(loop, y, positions, forces, now);
            std::vector<double> block((GearOrder - 1) * GearColumns);
            for (int b = 0; b < n; b++) {
                keepAccelerations(&now[PaperStateSize * b], &block[0]);
                for (int j = 1; j < GearOrder - 1; j++) {
                    const std::vector<double>& older = startAccelerations[startAccelerations.size() - j];
                    std::copy_n(&older[GearColumns * b], GearColumns, &block[GearColumns * j]);
                }
                gearStartHistory(timestep, startTimestep, &y[PaperStateSize * b], block.data(),
                                 &history[GearHistorySize * b]);
            }
        }
        loop([&](int first, int last) {
            for (int b = first; b < last; b++) {
                gearPredict(&history[GearHistorySize * b]);
                gearSites(bodies, b, &history[GearHistorySize * b], positions, index);
            }
        });
        const double* siteForces = forces();
        loop([&](int first, int last) {
            for (int b = first; b < last; b++)
                gearCorrect(bodies, b, timestep, siteForces, index, &history[GearHistorySize * b],
                            &raw[PaperStateSize * b]);
        });
    }
    loop([&](int first, int last) {
        for (int b = first; b < last; b++) {
            figures[b] = FinishFigures();
            finishBody(bodies, b, &raw[PaperStateSize * b], &y[PaperStateSize * b], true, &out[PaperStateSize * b],
                       figures[b]);
        }
    });
    FinishFigures total;
    for (const FinishFigures& body : figures)
        combineFigures(total, body);
    if (diverged(total)) {
        // Leave the state as it was: the start's accelerations of this step and the history go.
        if (stepsTaken < startSteps)
            startAccelerations.pop_back();
        else
            history.swap(savedHistory);
        return total;
    }
    const bool accept = stepsTaken >= startSteps;
    if (accept) {
        multistep = true;
        startAccelerations.clear();
        loop([&](int first, int last) {
            for (int b = first; b < last; b++)
                gearAccept(timestep, &out[PaperStateSize * b], &history[GearHistorySize * b]);
        });
    }
    y.swap(out);
    stepsTaken++;
    return total;
}

void PaperStepper::save(std::ostream& stream) const {
    const double parameters[2] = {timestep, startTimestep};
    stream.write(reinterpret_cast<const char*>(parameters), sizeof(parameters));
    const int counters[3] = {startSteps, stepsTaken, multistep ? 1 : 0};
    stream.write(reinterpret_cast<const char*>(counters), sizeof(counters));
    writeDoubles(stream, y);
    writeDoubles(stream, history);
    const int kept = static_cast<int>(startAccelerations.size());
    stream.write(reinterpret_cast<const char*>(&kept), sizeof(kept));
    for (const std::vector<double>& row : startAccelerations)
        writeDoubles(stream, row);
}

void PaperStepper::load(std::istream& stream) {
    double parameters[2];
    stream.read(reinterpret_cast<char*>(parameters), sizeof(parameters));
    int counters[3];
    stream.read(reinterpret_cast<char*>(counters), sizeof(counters));
    timestep = parameters[0];
    startTimestep = parameters[1];
    startSteps = counters[0];
    stepsTaken = counters[1];
    multistep = counters[2] != 0;
    const std::size_t n = static_cast<std::size_t>(bodies.getNumBodies());
    readDoubles(stream, y, PaperStateSize * n);
    readDoubles(stream, history, GearHistorySize * n);
    int kept = 0;
    stream.read(reinterpret_cast<char*>(&kept), sizeof(kept));
    startAccelerations.assign(kept, std::vector<double>());
    for (std::vector<double>& row : startAccelerations)
        readDoubles(stream, row, GearColumns * n);
}

} // namespace OmmAxes
