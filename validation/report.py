"""``omm-axes validate``: everything in validation/, then one report.md with its tables and figures.

Runs, in order: the paper's tables (:mod:`paper`), the energy-conservation scan
(:mod:`energy_conservation`), the section 3.3 example (:mod:`section33`) and the comparison with
OpenMM's constrained Verlet (:mod:`compare`, which includes the equilibrium comparison of
:mod:`equilibrium`), each writing its JSON and PNG files into the output folder;
then writes ``report.md`` from those files, with the settings and package versions. ``--quick``
runs every part in its quick form, on tiny systems and short runs. A part whose results are
already in the folder can be reused with ``--reuse``.

Usage: python validation/report.py [--quick] [--reuse] [--output validation/results]
"""

from __future__ import annotations

import argparse
import json
import platform as python_platform
import time
from pathlib import Path

RESULTS = Path(__file__).parent / "results"


def _versions() -> dict:
    import matplotlib
    import mdtraj
    import numpy
    import openmm
    import scipy

    import omm_axes

    return {
        "omm_axes": omm_axes.__version__,
        "openmm": openmm.__version__,
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
        "mdtraj": mdtraj.__version__,
        "matplotlib": matplotlib.__version__,
        "python": python_platform.python_version(),
    }


def _run_parts(output: Path, quick: bool, reuse: bool) -> dict:
    from omm_axes_validation import compare, energy_conservation, paper, section33

    parts = {
        "paper": (lambda: paper.write(output, quick), "paper.json"),
        "energy scan": (lambda: energy_conservation.write(output, quick), "energy_conservation.json"),
        "section33": (lambda: section33.write(output, t_end=8.0 if quick else 40.0), "section33.json"),
        "compare": (lambda: compare.write(output, quick), "compare.json"),
    }
    timings = {}
    for name, (job, result_file) in parts.items():
        if reuse and (output / result_file).exists():
            timings[name] = "reused"
            continue
        start = time.perf_counter()
        if job() != 0:
            raise RuntimeError(f"validation part {name} failed")
        timings[name] = round(time.perf_counter() - start, 1)
    return timings


def write_report(output: Path, timings: dict) -> Path:
    """report.md from the JSON files in ``output``."""
    from omm_axes_validation.paper import format_table

    paper_report = json.loads((output / "paper.json").read_text())
    section = json.loads((output / "section33.json").read_text())
    comparison = json.loads((output / "compare.json").read_text())
    equilibrium = comparison["equilibrium"]
    scan = json.loads((output / "energy_conservation.json").read_text())
    lines = [
        "# omm_axes validation report",
        "",
        f"Mode: {'quick' if paper_report.get('quick') else 'full'}. Versions: "
        + ", ".join(f"{k} {v}" for k, v in _versions().items())
        + (
            ". Results of earlier runs in this folder were reused."
            if all(t == "reused" for t in timings.values())
            else f". Wall time per part (s): {timings}."
        ),
        "",
        "## 1. The paper's Tables 2 and 3",
        "",
        "Energy variation = 100 (max E - min E) / |mean E| over the run (E sampled every step); rel. std ="
        " std(E) / |mean E|; drift = slope of a line fitted to E(t) over |mean E|; max dev. = max |u_i.u_j -"
        " delta_ij| over molecules, pairs and steps, stored (after the section-4 correction) and before it."
        " The paper's protocol, 300 K; settings in the table and in paper.json. RK4 and RK5 run at equal"
        " cost (the same force evaluations per simulated time).",
        "",
        format_table(paper_report),
        "### What limits the energy conservation",
        "",
        "The paper scheme on 16 molecules for 2.1 ps (NumPy backend, double precision, cutoff 0.9 nm) against"
        " the timestep, the width of the switching function (none: plain truncation) and the temperature:"
        " percentage energy variation. The paper attributes its figure to continuous forces; here the"
        " switching function is C2, so its third derivative jumps where pairs cross the switching distance"
        " and the cutoff. Reference and NumPy give the same figures (the table above), so precision is not"
        " the limit in double precision; single-precision forces (CPU platform) are (section 3).",
        "",
        "| T (K) | switch from (nm) | dt (fs) | energy variation (%) | max dev. stored |",
        "|---|---|---|---|---|",
        *[
            f"| {r['settings']['temperature']:.0f} | {r['settings']['switch_distance'] or 'none'} | "
            f"{r['settings']['timestep_fs']} | {r['energy_variation_percent']:.2e} | "
            f"{r['max_constraint_deviation']:.1e} |"
            for r in scan["runs"]
        ],
        "",
        f"Best: {scan['best']['energy_variation_percent']:.2e} % (paper Table 3: 1e-8 %).",
        "",
        "## 2. Section 3.3: the 2-D example",
        "",
        "![section 3.3](section33.png)",
        "",
        (output / "section33.md").read_text() if (output / "section33.md").exists() else "",
        f"Settings: {section['settings']}.",
        "",
        "## 3. Side by side with OpenMM's constraints",
        "",
        "OpenMM uses SETTLE for propane's rigid triangle (two equal bonds and equal end masses), so the "
        "constraint tolerance (1e-10 and the default 1e-5) makes no difference there; the CCMA table below "
        "uses propane with unequal bonds (C2-C3 0.160 nm), which SETTLE does not take. Verlet is started at "
        "v(-h/2) from the common rigid state, and its kinetic energy is the time-centred, constraint-projected "
        "one. The relative energy range is over |mean E|; on the CPU platform single-precision forces put a "
        "floor under every integrator.",
        "",
        "![energy against timestep and cost](compare_energy.png)",
        "",
        "| integrator | molecules | largest dt with range < 1e-4 (fs) | range | drift per ns | max constraint error"
        " | max angle error (rad) | steps/s | ns/day |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in comparison["largest_stable"]:
        lines.append(
            f"| {row['integrator']} | {row['molecules']} | {row['dt_fs']} | {row['rel_energy_range']:.1e} | "
            f"{row['rel_drift_per_ns']:.1e} | {row['max_constraint_error']:.1e} ({row['constraint_error_kind']}) | "
            + ("" if row.get("max_angle_error_rad") is None else f"{row['max_angle_error_rad']:.1e}")
            + f" | {row['steps_per_s']:.0f} | {row['ns_per_day']:.1f} |"
        )
    failures = sorted({(r["integrator"], r["molecules"], r["dt_fs"]) for r in comparison["runs"] if r["failed"]})
    lines += [
        "",
        "Failures (first failing timestep): "
        + (", ".join(f"{i} at N = {n}: {dt} fs" for i, n, dt in failures) or "none up to the largest timestep tried")
        + ".",
        "",
        "CCMA (unequal bonds, 16 molecules, Reference, 1 ps per run):",
        "",
        "| integrator | dt (fs) | relative energy range | max constraint error |",
        "|---|---|---|---|",
        *[
            f"| {r['integrator']} | {r['dt_fs']} | {r['rel_energy_range']:.1e} | {r['max_constraint_error']:.1e}"
            f" ({r['constraint_error_kind']}) |"
            for r in comparison.get("ccma", [])
            if not r["failed"]
        ],
        "",
        "![short-time divergence](compare_divergence.png)",
        "",
        "## 4. Equilibrium agreement",
        "",
        f"{equilibrium['molecules']} molecules, {equilibrium['platform']} platform, Langevin equilibration "
        f"{equilibrium['equilibration_ps']} ps, then {equilibrium['production_ps']} ps NVE with each integrator; "
        f"errors from {equilibrium['blocks']} blocks.",
        "",
        "![equilibrium](equilibrium.png)",
        "",
        "| property | paper scheme | Verlet + SETTLE | agree (< 2 sigma) |",
        "|---|---|---|---|",
    ]
    runs, verdict = equilibrium["runs"], equilibrium["agreement"]
    for key, label in (
        ("temperature_translational_K", "translational T (K)"),
        ("temperature_rotational_K", "rotational T (K)"),
        ("diffusion_nm2_per_ps", "D (nm^2/ps)"),
    ):
        (a, ea), (b, eb) = runs["paper"][key], runs["verlet"][key]
        lines.append(f"| {label} | {a:.4g} +- {ea:.2g} | {b:.4g} +- {eb:.2g} | {verdict[key]['agree']} |")
    for key, label in (("rdf_C1-C1", "RDF C1-C1"), ("rdf_C2-C2", "RDF C2-C2"), ("orientational_c1", "C_1(t) of u_1")):
        fraction = next(v for k, v in verdict[key].items() if k.startswith("fraction"))
        lines.append(f"| {label} | | | {verdict[key]['agree']} ({fraction:.0%} of points within 2 sigma) |")
    path = output / "report.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Run the validation and write report.md.")
    parser.add_argument("--quick", action="store_true", help="every part in its quick form")
    parser.add_argument("--reuse", action="store_true", help="reuse parts whose results are in the output folder")
    parser.add_argument("--output", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    return write(args.output, args.quick, args.reuse)


def write(output: Path, quick: bool = False, reuse: bool = False) -> int:
    """Run every part (or reuse those already in ``output``) and write report.md; returns 0."""
    output.mkdir(parents=True, exist_ok=True)
    timings = _run_parts(output, quick, reuse)
    path = write_report(output, timings)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
