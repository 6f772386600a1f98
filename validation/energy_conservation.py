"""Energy conservation of the paper scheme on 16-molecule propane against timestep, switching width and temperature.

The paper reports a 0.00000001 % energy variation over 1000 steps (Table 3) and attributes it
to the continuous forces of its truly periodic potential. With a cutoff, the forces are only as
smooth as the switching function makes them: S(x) = 1 - 10x^3 + 15x^4 - 6x^5 has continuous first
and second derivatives, so the forces have a kink in their derivative where a pair crosses the
switching distance or the cutoff, and a seventh-order scheme loses its order at every crossing.
This script measures how the variation depends on the timestep, the switching width and the
temperature (NumPy backend, double precision), so that the limit is shown rather than assumed.

Usage: python validation/energy_conservation.py [--quick] [--output validation/results]
"""

from __future__ import annotations

import argparse
import json
import platform
from pathlib import Path

import numpy as np

from omm_axes.app.runs import PropaneRun, run_propane
from omm_axes.models.propane import PAPER_TABLES

RESULTS = Path(__file__).parent / "results"
TIMESTEPS_FS = (4.2, 2.1, 1.05)
SWITCHES_NM = (None, 0.8, 0.6, 0.3)
TEMPERATURES_K = (300.0, 100.0)


def scan(quick: bool = False, log=print) -> dict:
    """The paper scheme over timesteps, switching widths and temperatures; ``quick``: fewer and shorter runs."""
    timesteps = TIMESTEPS_FS[:2] if quick else TIMESTEPS_FS
    temperatures = TEMPERATURES_K[:1] if quick else TEMPERATURES_K
    runs = []
    log(f"{'T/K':>6} {'switch/nm':>9} {'dt/fs':>6} {'steps':>6} {'variation %':>12} {'max dev':>9} {'dev before':>10}")
    for temperature in temperatures:
        for switch in SWITCHES_NM:
            for dt in timesteps:
                # The same simulated time for every dt: 2.1 ps (0.21 ps in the quick form).
                steps = int(round((100 if quick else 1000) * 2.1 / dt))
                settings = PropaneRun(
                    cells=2,
                    temperature=temperature,
                    cutoff=0.9,
                    switch_distance=switch,
                    timestep_fs=dt,
                    start_timestep_fs=dt / 4,
                    steps=steps,
                    report_interval=max(1, steps // 100),
                )
                summary = run_propane(settings).summary()
                runs.append(summary)
                log(
                    f"{temperature:6.0f} {switch if switch else 'none':>9} {dt:6.2f} {steps:6d} "
                    f"{summary['energy_variation_percent']:12.3e} {summary['max_constraint_deviation']:9.1e} "
                    f"{summary['max_constraint_deviation_before_correction']:10.1e}"
                )
    return {
        "description": "paper scheme, 16 propane molecules, cutoff 0.9 nm, NumPy backend, 2.1 ps per run",
        "paper_table_3": PAPER_TABLES[3],
        "python": platform.python_version(),
        "numpy": np.__version__,
        "runs": runs,
        "best": min(runs, key=lambda r: r["energy_variation_percent"]),
        "quick": quick,
    }


def write(output: Path, quick: bool = False) -> int:
    """Run the scan and write energy_conservation.json into the folder ``output``; returns 0."""
    report = scan(quick, log=lambda line: print(line, flush=True))
    output.mkdir(parents=True, exist_ok=True)
    path = output / "energy_conservation.json"
    path.write_text(json.dumps(report, indent=2))
    paper = PAPER_TABLES[3]["energy_variation_percent"]
    print(f"best: {report['best']['energy_variation_percent']:.3e} % (paper Table 3: {paper:g} %)")
    print(f"wrote {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one temperature, two timesteps, runs ten times shorter")
    parser.add_argument("--output", type=Path, default=RESULTS, help="folder for energy_conservation.json")
    args = parser.parse_args(argv)
    return write(args.output, args.quick)


if __name__ == "__main__":
    raise SystemExit(main())
