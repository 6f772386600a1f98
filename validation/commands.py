"""The validation's subcommands of ``omm-axes`` (entry point group ``omm_axes.commands``).

Each entry is a function that adds its subparser to the command line's subparsers and sets
``handler``, a function of the parsed arguments that returns the exit status. The command line
knows only this protocol, not the validation.
"""

from __future__ import annotations

import argparse
import importlib
from functools import partial
from pathlib import Path

from omm_axes.app.cli import make_output_folder

__all__ = [
    "compare",
    "npt",
    "paper",
    "stability",
    "thermostats",
    "validate",
    "validate_peptide",
    "validate_tip4pew",
    "validate_water",
]


def paper(commands) -> None:
    _part(
        commands,
        "paper",
        "reproduce the paper's Tables 2 and 3 (NumPy and OpenMM Reference)",
        "every run ten times shorter",
        "paper.json and paper.md",
    )


def compare(commands) -> None:
    parser = _part(
        commands,
        "compare",
        "side by side with OpenMM's constrained Verlet",
        "16 molecules, three timesteps, short runs",
        "compare.json and figures",
        options=("workers", "scheduler", "sweep_folder"),
    )
    parser.add_argument(
        "--workers",
        type=int,
        help="worker processes of the timestep scans (default 1; 0, the default of --quick: none)",
    )
    parser.add_argument("--scheduler", metavar="ADDRESS", help="a running dask scheduler for the timestep scans")
    parser.add_argument("--sweep-folder", type=Path, help="keep the scans' sweeps here (rerunning resumes them)")


def stability(commands) -> None:
    _part(
        commands,
        "stability",
        "largest stable step of each scheme on propane, rigid water and flexible bonds (CPU)",
        "a short ladder of short runs, a smaller water box",
        "stability.json and stability.md",
    )


def npt(commands) -> None:
    from omm_axes_validation import npt as part

    parser = commands.add_parser("npt", help="the barostat for rigid bodies: exact ideal gas, propane beside OpenMM")
    part.add_arguments(parser)  # --quick, --output and the state point's options
    parser.set_defaults(handler=_run_npt)


def _run_npt(args: argparse.Namespace) -> int:
    from omm_axes_validation import npt as part

    make_output_folder(args.output)
    return part.write(args.output, quick=args.quick, settings=part.settings_from(args))


def thermostats(commands) -> None:
    options = ("platform", "nve_cells", "nvt_cells", "nve_ps", "nvt_ps", "nve_timesteps", "nvt_timesteps")
    options += ("equilibration_ps", "friction", "reanalyse_file")
    parser = _part(
        commands,
        "thermostats",
        "NVE and NVT of rigid propane: splitting, thermostats and OpenMM's constrained integrators",
        "16 molecules on Reference, short runs (seconds)",
        "thermostats.json, .md and .png",
        options=options,
    )
    parser.add_argument("--platform", help="OpenMM platform (default CPU; Reference with --quick)")
    parser.add_argument("--nve-cells", type=int, help="NVE box: 2*cells^3 molecules (default 2; 10: 2000)")
    parser.add_argument("--nvt-cells", type=int, nargs="+", help="NVT boxes (default 2; 5 10: 250 and 2000)")
    parser.add_argument("--nve-ps", type=float, help="NVE length per run, ps (default 10; quick 0.1)")
    parser.add_argument("--nvt-ps", type=float, help="NVT production per run, ps (default 20; quick 0.3)")
    parser.add_argument("--nve-timesteps", type=float, nargs="+", help="fs (default 2 4)")
    parser.add_argument("--nvt-timesteps", type=float, nargs="+", help="fs (default 1 2 4; quick 2)")
    parser.add_argument(
        "--equilibration-ps", type=float, help="NVT equilibration per run, ps (twice that before all; default 2)"
    )
    parser.add_argument("--friction", type=float, help="thermostat friction, 1/ps (default 1; quick 5)")
    parser.add_argument(
        "--reanalyse",
        dest="reanalyse_file",
        type=Path,
        metavar="JSON",
        help="run nothing: recompute the checks of a thermostats.json from its stored series into --output",
    )


def validate(commands) -> None:
    parser = _part(
        commands,
        "report",
        "run paper, section 3.3, compare, equilibrium, thermostats, water, TIP4P-Ew; write report.md",
        "every part in its quick form (minutes)",
        "report.md and its files",
        command="validate",
        options=("reuse",),
    )
    parser.add_argument("--reuse", action="store_true", help="reuse parts already in the output folder")


def validate_water(commands) -> None:
    parser = _part(
        commands,
        "water",
        "rigid water of every openmm.app model: largest stable steps, energy, O-O RDF",
        "30 molecules, two rungs of 40 steps",
        "water.json and water.md",
        command="validate-water",
        options=("models",),
    )
    parser.add_argument("--models", nargs="+", help="water models (default: all that OpenMM ships)")


def validate_tip4pew(commands) -> None:
    from omm_axes_validation import tip4pew as part

    parser = commands.add_parser(
        "validate-tip4pew", help="TIP4P-Ew: NPT density, NVE energy, O-O g(r), diffusion and speed against OpenMM"
    )
    part.add_arguments(parser, output=Path("."))  # --quick, --output and the run lengths
    parser.set_defaults(
        handler=partial(
            _run_part,
            "tip4pew",
            ("molecules", "nve_ps", "ladder_ps", "npt_ps", "equilibration_ps", "nve_timesteps_fs"),
        )
    )


def validate_peptide(commands) -> None:
    from omm_axes_validation import peptide as part

    parser = commands.add_parser(
        "validate-peptide",
        help="alanine dipeptide (amber14, HBonds): RATTLE beside rigid water, NVE and NVT against OpenMM",
    )
    part.add_arguments(parser, output=Path("."))  # --quick, --output
    options = ("vacuum_only", "vacuum_ps", "reference_ps", "solvated_only", "solvated_ps", "nvt_start_ps")
    parser.set_defaults(handler=partial(_run_part, "peptide", options))


def _part(
    commands, module: str, summary: str, quick: str, outputs: str, command: str | None = None, options=()
) -> argparse.ArgumentParser:
    """The subparser of the validation part ``module``: --quick, --output, and a handler that calls its
    ``write(output, quick=..., **options)``, ``options`` being further arguments the caller adds."""
    parser = commands.add_parser(command or module, help=summary)
    parser.add_argument("--quick", action="store_true", help=quick)
    parser.add_argument("--output", type=Path, default=Path("."), help=f"folder for {outputs}")
    parser.set_defaults(handler=partial(_run_part, module, tuple(options)))
    return parser


def _run_part(module: str, options: tuple[str, ...], args: argparse.Namespace) -> int:
    part = importlib.import_module(f"omm_axes_validation.{module}")
    make_output_folder(args.output)
    return part.write(args.output, quick=args.quick, **{name: getattr(args, name) for name in options})
