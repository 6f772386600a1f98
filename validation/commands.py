"""The validation's subcommands of ``omm-axes`` (entry point group ``omm_axes.commands``).

Each entry is a function that adds its subparser to the command line's subparsers and sets
``handler``, a function of the parsed arguments that returns the exit status. The command line
knows only this protocol, not the validation.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from omm_axes.app.cli import make_output_folder

__all__ = ["compare", "paper", "validate"]


def paper(commands) -> None:
    parser = commands.add_parser("paper", help="reproduce the paper's Tables 2 and 3 (NumPy and OpenMM Reference)")
    parser.add_argument("--quick", action="store_true", help="every run ten times shorter")
    parser.add_argument("--output", type=Path, default=Path("."), help="folder for paper.json and paper.md")
    parser.set_defaults(handler=_run_paper)


def compare(commands) -> None:
    parser = commands.add_parser("compare", help="side by side with OpenMM's constrained Verlet")
    parser.add_argument("--quick", action="store_true", help="16 molecules, three timesteps, short runs")
    parser.add_argument("--output", type=Path, default=Path("."), help="folder for compare.json and figures")
    parser.add_argument(
        "--workers",
        type=int,
        help="worker processes of the timestep scans (default 1; 0, the default of --quick: none)",
    )
    parser.add_argument("--scheduler", metavar="ADDRESS", help="a running dask scheduler for the timestep scans")
    parser.add_argument("--sweep-folder", type=Path, help="keep the scans' sweeps here (rerunning resumes them)")
    parser.set_defaults(handler=_run_compare)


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
    return part.write(args.output, args.quick, args.workers, args.scheduler, args.sweep_folder)


def _run_validate(args: argparse.Namespace) -> int:
    from omm_axes_validation import report

    make_output_folder(args.output)
    return report.write(args.output, quick=args.quick, reuse=args.reuse)
