"""Benchmark and profile behind the performance figures in validation/results/.

Runs the benchmark of :mod:`omm_axes.app.benchmark` (contenders interleaved, one process per
measurement) in three parts, each writing NAME.json, NAME.md and NAME.png, then profiles 100
steps of the paper scheme at 2000 molecules on the CPU platform with cProfile and writes the
summary, so that the figures and where the time goes are recorded together. The parts: the
default sizes on the CPU platform (bench.*), 16 molecules on the Reference platform
(bench_reference16.*) and the scaling from 2000 to 31250 molecules (bench_slope.*).

Usage: python validation/bench.py [--parts bench bench_reference16 bench_slope] [--repetitions 3]
       [--seconds 2] [--output validation/results]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
from pathlib import Path

from omm_axes.app.benchmark import run_benchmark, write_results
from omm_axes.app.simulation import make_simulation

RESULTS = Path(__file__).parent / "results"


def profile_paper_scheme(molecules_cells: int = 10, steps: int = 100) -> str:
    """cProfile summary of ``steps`` AxisIntegrator steps (paper scheme) on the CPU platform."""
    from openmm import unit

    from omm_axes import AxisIntegrator
    from omm_axes.models.propane import build_propane

    box = build_propane(cells=molecules_cells, temperature=300.0, seed=0)
    system, topology, positions = box.to_openmm(cutoff=0.9, switch_distance=0.6)
    integrator = AxisIntegrator(2.1 * unit.femtoseconds, method="paper")
    simulation = make_simulation(system, topology, integrator, "CPU", positions=positions, velocities=box.velocities)
    simulation.step(20)
    profiler = cProfile.Profile()
    profiler.runcall(simulation.step, steps)
    stream = io.StringIO()
    pstats.Stats(profiler, stream=stream).sort_stats("tottime").print_stats(20)
    header = f"# cProfile of {steps} AxisIntegrator steps (paper scheme), {box.n_molecules} molecules, CPU platform\n"
    return header + stream.getvalue()


#: The parts of the recorded benchmark: name -> (platform, molecules, contenders).
PARTS = {
    "bench": ("CPU", (16, 250, 2000, 8192), ("force", "verlet", "paper", "rk5", "rk4", "numpy")),
    "bench_reference16": ("Reference", (16,), ("force", "verlet", "paper")),
    "bench_slope": ("CPU", (2000, 31250), ("force", "verlet", "paper", "numpy")),
}


def write(output: Path, parts=tuple(PARTS), repetitions: int = 3, seconds: float = 2.0, profile: bool = True) -> int:
    """Run the benchmark ``parts`` and the profile; write NAME.json, NAME.md, NAME.png and the profile; returns 0."""
    output.mkdir(parents=True, exist_ok=True)
    for name in parts:
        platform, molecules, contenders = PARTS[name]
        result = run_benchmark(molecules, contenders, platform, repetitions, seconds)
        write_results(result, output, name)
    written = [*parts]
    if profile:
        (output / "profile_2000_cpu_after.txt").write_text(profile_paper_scheme())
        written.append("profile_2000_cpu_after.txt")
    print(f"wrote {', '.join(written)} in {output}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", nargs="+", choices=list(PARTS), default=list(PARTS))
    parser.add_argument("--repetitions", type=int, default=3)
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--output", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    return write(args.output, args.parts, args.repetitions, args.seconds)


if __name__ == "__main__":
    raise SystemExit(main())
