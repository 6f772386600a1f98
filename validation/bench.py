"""Benchmark and profile behind the performance figures in validation/results/.

Runs ``omm-axes bench`` (contenders interleaved, one process per measurement) in three parts,
each writing NAME.json, NAME.md and NAME.png, then profiles 100 steps of the paper scheme at
2000 molecules on the CPU platform with cProfile and writes the summary, so that the figures and
where the time goes are recorded together. The parts: the default sizes on the CPU platform
(bench.*), 16 molecules on the Reference platform (bench_reference16.*) and the scaling from
2000 to 31250 molecules (bench_slope.*).

Usage: python validation/bench.py [--parts bench bench_reference16 bench_slope] [--repetitions 3]
       [--seconds 2] [--output validation/results]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
from pathlib import Path

from omm_axes.app.cli import main as omm_axes_main

RESULTS = Path(__file__).parent / "results"


def profile_paper_scheme(molecules_cells: int = 10, steps: int = 100) -> str:
    """cProfile summary of ``steps`` AxisIntegrator steps (paper scheme) on the CPU platform."""
    import openmm
    from openmm import unit
    from openmm.app import Simulation

    from omm_axes import AxisIntegrator
    from omm_axes.models.propane import build_propane

    box = build_propane(cells=molecules_cells, temperature=300.0, seed=0)
    system, topology, positions = box.to_openmm(cutoff=0.9, switch_distance=0.6)
    integrator = AxisIntegrator(2.1 * unit.femtoseconds, method="paper")
    simulation = Simulation(topology, system, integrator, openmm.Platform.getPlatformByName("CPU"))
    simulation.context.setPositions(positions)
    simulation.context.setVelocities(box.velocities)
    simulation.step(20)
    profiler = cProfile.Profile()
    profiler.runcall(simulation.step, steps)
    stream = io.StringIO()
    pstats.Stats(profiler, stream=stream).sort_stats("tottime").print_stats(20)
    header = f"# cProfile of {steps} AxisIntegrator steps (paper scheme), {box.n_molecules} molecules, CPU platform\n"
    return header + stream.getvalue()


#: The parts of the recorded benchmark: name -> (platform, molecules, contenders).
PARTS = {
    "bench": ("CPU", ("16", "250", "2000", "8192"), ("force", "verlet", "paper", "rk5", "rk4", "numpy")),
    "bench_reference16": ("Reference", ("16",), ("force", "verlet", "paper")),
    "bench_slope": ("CPU", ("2000", "31250"), ("force", "verlet", "paper", "numpy")),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", nargs="+", choices=list(PARTS), default=list(PARTS))
    parser.add_argument("--repetitions", default="3")
    parser.add_argument("--seconds", default="2")
    parser.add_argument("--output", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    args.output.mkdir(parents=True, exist_ok=True)
    for name in args.parts:
        platform, molecules, contenders = PARTS[name]
        folder = args.output / f".{name}"
        status = omm_axes_main(
            [
                "bench",
                "--platform",
                platform,
                "--molecules",
                *molecules,
                "--contenders",
                *contenders,
                "--repetitions",
                args.repetitions,
                "--seconds",
                args.seconds,
                "--output",
                str(folder),
            ]
        )
        if status != 0:
            return status
        for suffix in ("json", "md", "png"):
            (folder / f"bench.{suffix}").replace(args.output / f"{name}.{suffix}")
        folder.rmdir()
    (args.output / "profile_2000_cpu_after.txt").write_text(profile_paper_scheme())
    print(f"wrote {', '.join(args.parts)} and profile_2000_cpu_after.txt in {args.output}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
