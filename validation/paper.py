"""The paper's Tables 2 and 3, reproduced with its protocol, beside the paper's figures.

Protocol (Perram & Petersen, section 5): BCC start, Table 1 parameters, RK5 for 7 steps of
0.52 fs, then the seventh-order predictor-corrector at 2.1 fs, 64-bit arithmetic; Table 2 is
2 molecules for 3000 steps, Table 3 16 molecules for 1000 steps. The paper gives no
temperature and no cutoff: the start is at 300 K, and

* on the NumPy backend the paper's "truly periodic" potential is the sum over all periodic
  images within 2.5 sigma = 0.98 nm (the 2-molecule box is only 0.928 nm wide), switched from
  0.5 nm so that the forces are continuous;
* on OpenMM's Reference platform (double precision) the cutoff can be at most half the box:
  0.464 nm for Table 2 (switched from 0.35 nm), 0.9 nm for Table 3 (switched from 0.5 nm).
  There each OpenMM step is one 2.1 fs step, so the start is 8 RK5 steps of 0.525 fs.

Figures, per run, over the energy sampled every step: the percentage variation in energy
100 (max E - min E) / |mean E| (the paper's measure, read as the full range), the relative
standard deviation std(E) / |mean E| and the relative drift (slope of a line fitted to E(t),
divided by |mean E|, per ps); and the maximum of |u_i.u_j - delta_ij| over molecules, pairs and
steps, stored (after the correction) and before the correction.

The paper's scheme is also run against RK4 and RK5 alone at equal cost: the same number of
force evaluations per unit of simulated time (Gear's PEC makes 1 per 2.1 fs step, so RK4 runs at
8.4 fs and RK5 at 12.6 fs) over the same simulated time.

Usage: python validation/paper.py [--quick] [--output validation/results]
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

from omm_axes.app.runs import PropaneRun, run_propane
from omm_axes.models.propane import PAPER_TABLES

RESULTS = Path(__file__).parent / "results"
PC_STEP_FS = 2.1
RK_STEP_FS = 0.52
#: Timestep of each scheme at the cost of the paper's (force evaluations per fs equal).
EVALUATIONS_PER_STEP = {"paper": 1, "rk4": 4, "rk5": 6}
EQUAL_COST_STEP_FS = {name: evaluations * PC_STEP_FS for name, evaluations in EVALUATIONS_PER_STEP.items()}


@dataclass(frozen=True)
class Backend:
    name: str
    platform: str
    image_sum: bool
    cutoff: dict[int, float]  # by table
    switch: dict[int, float]


BACKENDS = (
    Backend("numpy", "numpy", True, {2: 0.98, 3: 0.98}, {2: 0.5, 3: 0.5}),
    Backend("openmm-reference", "Reference", False, {2: 0.464, 3: 0.9}, {2: 0.35, 3: 0.5}),
)


def run_table(
    table: int, backend: Backend, method: str = "paper", steps: int | None = None, temperature: float = 300.0
) -> dict:
    """One table on one backend with one scheme; returns a row of paper.json."""
    reference = PAPER_TABLES[table]
    paper_steps = reference["steps"] if steps is None else steps
    dt = EQUAL_COST_STEP_FS[method]
    n_steps = max(1, round(paper_steps * PC_STEP_FS / dt))
    settings = PropaneRun(
        cells=1 if table == 2 else 2,
        temperature=temperature,
        cutoff=backend.cutoff[table],
        switch_distance=backend.switch[table],
        image_sum=backend.image_sum,
        platform=backend.platform,
        integrator=method,
        timestep_fs=dt,
        start_timestep_fs=RK_STEP_FS if backend.platform == "numpy" else None,
        steps=n_steps,
        report_interval=1,
    )
    result = run_propane(settings)
    rk_step = (RK_STEP_FS if backend.platform == "numpy" else PC_STEP_FS / 4) if method == "paper" else None
    return {
        "table": table,
        "molecules": result.molecules,
        "steps": n_steps,
        "method": method,
        "rk_step_fs": rk_step,
        "pc_step_fs": dt if method == "paper" else None,
        "timestep_fs": dt,
        "backend": backend.name,
        "cutoff_nm": backend.cutoff[table],
        "switch_distance_nm": backend.switch[table],
        "image_sum": backend.image_sum,
        "temperature_K": temperature,
        "energy_variation_percent": result.statistics["energy_variation_percent"],
        "relative_std": result.statistics["relative_std"],
        "relative_drift_per_ps": result.statistics["relative_drift_per_ps"],
        "max_scalar_product_deviation": result.diagnostics["max_constraint_deviation"],
        "max_scalar_product_deviation_before_correction": result.diagnostics[
            "max_constraint_deviation_before_correction"
        ],
        "force_evaluations": result.diagnostics["force_evaluations"],
        "wall_time_s": result.wall_time_s,
        "paper": {
            "energy_variation_percent": reference["energy_variation_percent"],
            "max_scalar_product_deviation": reference["max_scalar_product_deviation"],
        },
    }


def reproduce(quick: bool = False, methods=("paper", "rk4", "rk5"), progress=None) -> dict:
    """All tables, backends and schemes; ``quick`` shortens every run tenfold."""
    rows = []
    for table in (2, 3):
        steps = PAPER_TABLES[table]["steps"] // (10 if quick else 1)
        for backend in BACKENDS:
            for method in methods:
                rows.append(run_table(table, backend, method, steps))
                if progress is not None:
                    progress(rows[-1])
    return {"tables": rows, "quick": quick}


def format_table(report: dict) -> str:
    """The measured figures beside the paper's, as Markdown."""
    lines = [
        "| table | molecules | backend | scheme | dt (fs) | steps | energy variation (%) | rel. std | "
        "drift (1/ps) | max dev. stored | max dev. before corr. |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for table in (2, 3):
        paper = PAPER_TABLES[table]
        lines.append(
            f"| {table} | {paper['molecules']} | **paper** | RK5 + PC | 2.1 | {paper['steps']} | "
            f"**{paper['energy_variation_percent']:.0e}** | | | **{paper['max_scalar_product_deviation']:.0e}** | |"
        )
        for row in (r for r in report["tables"] if r["table"] == table):
            lines.append(
                f"| {table} | {row['molecules']} | {row['backend']} | {row['method']} | {row['timestep_fs']:.2f} | "
                f"{row['steps']} | {row['energy_variation_percent']:.2e} | {row['relative_std']:.1e} | "
                f"{row['relative_drift_per_ps']:.1e} | {row['max_scalar_product_deviation']:.1e} | "
                f"{row['max_scalar_product_deviation_before_correction']:.1e} |"
            )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Reproduce the paper's Tables 2 and 3.")
    parser.add_argument("--quick", action="store_true", help="runs ten times shorter")
    parser.add_argument("--output", type=Path, default=RESULTS, help="folder for paper.json and paper.md")
    args = parser.parse_args(argv)
    return write(args.output, args.quick)


def write(output: Path, quick: bool = False) -> int:
    """Reproduce the tables and write paper.json and paper.md into ``output``; returns 0."""
    report = reproduce(
        quick,
        progress=lambda row: print(f"table {row['table']} {row['backend']} {row['method']} done", flush=True),
    )
    output.mkdir(parents=True, exist_ok=True)
    (output / "paper.json").write_text(json.dumps(report, indent=2))
    table = format_table(report)
    (output / "paper.md").write_text(table)
    print(table)
    print(f"wrote {output / 'paper.json'} and {output / 'paper.md'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
