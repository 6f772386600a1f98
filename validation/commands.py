"""The validation's subcommands of ``omm-axes`` (entry point group ``omm_axes.commands``).

Each entry is a function that adds its subparser to the command line's subparsers and sets
``handler``, a function of the parsed arguments that returns the exit status. The command line
knows only this protocol, not the validation.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from omm_axes.app.cli import make_output_folder

__all__ = ["compare", "paper", "thermostats", "validate"]


def paper(commands) -> None:
    parser = commands.add_parser("paper", help="reproduce the paper's Tables 2 and 3 (NumPy and OpenMM Reference)")
    parser.add_argument("--quick", action="store_true", help="every run ten times shorter")
    parser.add_argument("--output", type=Path, default=Path("."), help="folder for paper.json and paper.md")
    parser.set_defaults(handler=_run_paper)


def compare(commands) -> None:
    parser = commands.add_parser("compare", help="side by side with OpenMM's constrained Verlet")
    parser.add_argument("--quick", action="store_true", help="16 molecules, three timesteps, short runs")
    parser.add_argument("--output", type=Path, default=Path("."), help="folder for compare.json and figures")
    parser.set_defaults(handler=_run_compare)


def thermostats(commands) -> None:
    parser = commands.add_parser(
        "thermostats", help="NVE and NVT of rigid propane: splitting, thermostats and OpenMM's constrained integrators"
    )
    parser.add_argument("--quick", action="store_true", help="16 molecules on Reference, short runs (seconds)")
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
    parser.add_argument("--output", type=Path, default=Path("."), help="folder for thermostats.json, .md and .png")
    parser.set_defaults(handler=_run_thermostats)


def validate(commands) -> None:
    parser = commands.add_parser("validate", help="run paper, section 3.3, compare, equilibrium; write report.md")
    parser.add_argument("--quick", action="store_true", help="every part in its quick form (minutes)")
    parser.add_argument("--reuse", action="store_true", help="reuse parts already in the output folder")
    parser.add_argument("--output", type=Path, default=Path("."), help="folder for report.md and its files")
    parser.set_defaults(handler=_run_validate)


def _run_paper(args: argparse.Namespace) -> int:
    from omm_axes_validation import paper as part

    make_output_folder(args.output)
    return part.write(args.output, quick=args.quick)


def _run_compare(args: argparse.Namespace) -> int:
    from omm_axes_validation import compare as part

    make_output_folder(args.output)
    return part.write(args.output, quick=args.quick)


def _run_thermostats(args: argparse.Namespace) -> int:
    from omm_axes_validation import thermostats as part

    make_output_folder(args.output)
    options = {
        key: getattr(args, key)
        for key in (
            "platform",
            "nve_cells",
            "nvt_cells",
            "nve_ps",
            "nvt_ps",
            "nve_timesteps",
            "nvt_timesteps",
            "equilibration_ps",
            "friction",
        )
    }
    return part.write(args.output, quick=args.quick, **options)


def _run_validate(args: argparse.Namespace) -> int:
    from omm_axes_validation import report

    make_output_folder(args.output)
    return report.write(args.output, quick=args.quick, reuse=args.reuse)
