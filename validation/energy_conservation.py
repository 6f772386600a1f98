"""Energy conservation of the paper scheme on 16-molecule propane against timestep, forces and temperature.

The paper reports a 0.00000001 % energy variation over 1000 steps (Table 3) and attributes it
to the continuous forces of its truly periodic potential. With a cutoff at 0.9 nm the forces are
only as smooth as the switching function makes them: S(x) = 1 - 10x^3 + 15x^4 - 6x^5 has
continuous first and second derivatives, so the derivative of the forces has a kink where a pair
crosses the switching distance or the cutoff. The long-range case (all-image sum, cutoff 1.8 nm,
switched from 1.0 nm) has the same kind of switch but far out, where the pair forces are small;
there the variation falls with an order of about 7 from 4.2 to 0.525 fs, the scheme's own
truncation error. This script measures the variation against the timestep for every case (NumPy
backend, double precision, energy sampled every step), the order between successive timesteps
and the timestep at which the paper's figure is reached, so that the limit is shown rather than
assumed.

Usage: python validation/energy_conservation.py [--quick] [--output validation/results]
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import platform
from pathlib import Path

import numpy as np

from omm_axes.app.runs import PropaneRun, run_propane
from omm_axes.models.propane import PAPER_TABLES

RESULTS = Path(__file__).parent / "results"
TIMESTEPS_FS = (4.2, 2.1, 1.05, 0.525)
SWITCHES_NM = (None, 0.8, 0.6, 0.3)
TEMPERATURES_K = (300.0, 100.0)
CUTOFF_NM = 0.9
# Smooth long-range forces: every periodic image within 1.8 nm, switched from 1.0 nm.
LONG_RANGE = {"cutoff": 1.8, "switch_distance": 1.0, "image_sum": True}
LONG_RANGE_TEMPERATURE_K = 300.0
PAPER_VARIATION_PERCENT = PAPER_TABLES[3]["energy_variation_percent"]


def orders(timesteps: list[float], variations: list[float]) -> list[dict]:
    """Measured order between successive timesteps: log(v_i / v_j) / log(dt_i / dt_j); None where undefined."""
    points = list(zip(timesteps, variations, strict=True))
    result = []
    for (dt_a, v_a), (dt_b, v_b) in itertools.pairwise(points):
        order = None
        if v_a > 0 and v_b > 0 and dt_a != dt_b:
            order = math.log(v_a / v_b) / math.log(dt_a / dt_b)
        result.append({"from_fs": dt_a, "to_fs": dt_b, "order": order})
    return result


def timestep_at(target: float, timesteps: list[float], variations: list[float]) -> tuple[float, list[float]] | None:
    """The timestep at which the variation reaches ``target``, interpolated in log-log between the
    first bracketing pair of measured points (largest timestep first), with that pair; None if no
    pair brackets it (no extrapolation)."""
    points = sorted(zip(timesteps, variations, strict=True), reverse=True)
    for (dt_a, v_a), (dt_b, v_b) in itertools.pairwise(points):
        if v_a > target >= v_b > 0:
            fraction = math.log(target / v_a) / math.log(v_b / v_a)
            return math.exp(math.log(dt_a) + fraction * math.log(dt_b / dt_a)), [dt_a, dt_b]
    return None


def _case(settings: dict) -> tuple:
    return (settings["temperature"], settings["cutoff"], settings["switch_distance"], settings["image_sum"])


def series(runs: list[dict]) -> list[dict]:
    """The runs grouped by case (temperature, cutoff, switch, image sum), timesteps largest first,
    with the measured orders and the timestep of the paper's Table 3 figure."""
    cases: dict[tuple, list[dict]] = {}
    for run in runs:
        cases.setdefault(_case(run["settings"]), []).append(run)
    result = []
    for (temperature, cutoff, switch, image_sum), members in cases.items():
        members = sorted(members, key=lambda r: -r["settings"]["timestep_fs"])
        timesteps = [r["settings"]["timestep_fs"] for r in members]
        variations = [r["energy_variation_percent"] for r in members]
        reached = timestep_at(PAPER_VARIATION_PERCENT, timesteps, variations)
        result.append(
            {
                "temperature": temperature,
                "cutoff": cutoff,
                "switch_distance": switch,
                "image_sum": image_sum,
                "timesteps_fs": timesteps,
                "energy_variation_percent": variations,
                "orders": orders(timesteps, variations),
                "paper_figure_timestep_fs": None if reached is None else reached[0],
                "paper_figure_bracket_fs": None if reached is None else reached[1],
            }
        )
    return result


def _run(temperature: float, dt: float, quick: bool, cutoff: float, switch: float | None, image_sum: bool) -> dict:
    # The same simulated time for every dt: 2.1 ps (0.21 ps in the quick form); E sampled every step.
    steps = int(round((100 if quick else 1000) * 2.1 / dt))
    settings = PropaneRun(
        cells=2,
        temperature=temperature,
        cutoff=cutoff,
        switch_distance=switch,
        image_sum=image_sum,
        timestep_fs=dt,
        start_timestep_fs=dt / 4,
        steps=steps,
        report_interval=1,
    )
    return run_propane(settings).summary()


def scan(quick: bool = False, log=print) -> dict:
    """The paper scheme over timesteps, switching widths and temperatures at cutoff 0.9 nm, and the
    long-range case at 300 K; ``quick``: fewer and shorter runs."""
    timesteps = TIMESTEPS_FS[:2] if quick else TIMESTEPS_FS
    long_range_timesteps = TIMESTEPS_FS[:3] if quick else TIMESTEPS_FS
    temperatures = TEMPERATURES_K[:1] if quick else TEMPERATURES_K
    cases = [(t, dt, CUTOFF_NM, switch, False) for t in temperatures for switch in SWITCHES_NM for dt in timesteps]
    cases += [(LONG_RANGE_TEMPERATURE_K, dt, *LONG_RANGE.values()) for dt in long_range_timesteps]
    runs = []
    log(
        f"{'T/K':>6} {'cutoff':>6} {'switch/nm':>9} {'images':>6} {'dt/fs':>6} {'steps':>6} {'variation %':>12} "
        f"{'max dev':>9} {'dev before':>10}"
    )
    for temperature, dt, cutoff, switch, image_sum in cases:
        summary = _run(temperature, dt, quick, cutoff, switch, image_sum)
        runs.append(summary)
        log(
            f"{temperature:6.0f} {cutoff:6.2f} {switch if switch else 'none':>9} {'all' if image_sum else 'min':>6} "
            f"{dt:6.3f} {summary['settings']['steps']:6d} {summary['energy_variation_percent']:12.3e} "
            f"{summary['max_constraint_deviation']:9.1e} {summary['max_constraint_deviation_before_correction']:10.1e}"
        )
    grouped = series(runs)
    long_range = next(s for s in grouped if s["image_sum"])
    return {
        "description": (
            "paper scheme, 16 propane molecules, NumPy backend, 2.1 ps per run (0.21 ps in the quick form), "
            "energy sampled every step, "
            "every run of the scan made in one invocation: cutoff 0.9 nm (minimum image; plain or switched) at "
            "300 and 100 K, and the long-range case (all-image sum, cutoff 1.8 nm, switched from 1.0 nm) at 300 K. "
            "series: the runs by case, with the measured order between successive timesteps, "
            "log(v_i / v_j) / log(dt_i / dt_j), and the timestep at which the variation reaches the paper's "
            "Table 3 figure, interpolated in log-log between the bracketing measured points (null where none "
            "bracket it)"
        ),
        "paper_table_3": PAPER_TABLES[3],
        "python": platform.python_version(),
        "numpy": np.__version__,
        "runs": runs,
        "series": grouped,
        "long_range": long_range,
        "best": min(runs, key=lambda r: r["energy_variation_percent"]),
        "quick": quick,
    }


def case_label(case: dict) -> str:
    """'cutoff 0.9 nm, switched from 0.6 nm', 'cutoff 0.9 nm, plain' or the long-range case's label."""
    switch = f"switched from {case['switch_distance']} nm" if case["switch_distance"] else "plain"
    images = "all images, " if case["image_sum"] else ""
    return f"{images}cutoff {case['cutoff']} nm, {switch}"


def plot(report: dict, path: Path) -> None:
    """Energy variation against timestep, log-log, one line per case, with the paper's figure."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(6.4, 4.8))
    for case in report["series"]:
        if not case["switch_distance"]:
            continue  # the plain cutoff stays at percent level, off the scale of the others
        style = {"lw": 3.5, "color": "0.6", "zorder": 1} if case["image_sum"] else {"lw": 1.0, "zorder": 2}
        axes.loglog(
            case["timesteps_fs"],
            case["energy_variation_percent"],
            "o-" if case["temperature"] == 300 else "s--",
            label=f"{case['temperature']:.0f} K, {case_label(case)}",
            ms=4,
            **style,
        )
    long_range = report["long_range"]
    dt = np.array(long_range["timesteps_fs"])
    anchor = long_range["timesteps_fs"].index(2.1) if 2.1 in long_range["timesteps_fs"] else 0
    guide = long_range["energy_variation_percent"][anchor] * (dt / dt[anchor]) ** 7
    axes.loglog(dt, guide, ":", color="k", zorder=3, label="h^7 through the long-range point at 2.1 fs")
    axes.axhline(PAPER_VARIATION_PERCENT, color="r", lw=0.8, ls="-.", label="paper, Table 3 (1e-8 %)")
    steps = sorted({t for case in report["series"] for t in case["timesteps_fs"]})
    axes.set_xticks(steps, [f"{t:g}" for t in steps])
    axes.minorticks_off()
    axes.set_xlabel("timestep (fs)")
    axes.set_ylabel(f"energy variation over {0.21 if report['quick'] else 2.1} ps (%)")
    axes.legend(fontsize=7)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def write(output: Path, quick: bool = False) -> int:
    """Run the scan, write energy_conservation.json and .png into the folder ``output``; returns 0."""
    report = scan(quick, log=lambda line: print(line, flush=True))
    output.mkdir(parents=True, exist_ok=True)
    path = output / "energy_conservation.json"
    path.write_text(json.dumps(report, indent=2))
    plot(report, output / "energy_conservation.png")
    long_range = report["long_range"]
    print(f"best: {report['best']['energy_variation_percent']:.3e} % (paper Table 3: {PAPER_VARIATION_PERCENT:g} %)")
    print(
        "long range: orders "
        + ", ".join("none" if o["order"] is None else f"{o['order']:.2f}" for o in long_range["orders"])
        + f"; paper figure at {long_range['paper_figure_timestep_fs']} fs"
    )
    print(f"wrote {path}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--quick", action="store_true", help="one temperature, fewer timesteps, runs ten times shorter"
    )
    parser.add_argument("--output", type=Path, default=RESULTS, help="folder for energy_conservation.json and .png")
    args = parser.parse_args(argv)
    return write(args.output, args.quick)


if __name__ == "__main__":
    raise SystemExit(main())
