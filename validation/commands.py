"""The validation's subcommands of ``omm-axes`` (entry point group ``omm_axes.commands``).

Each entry is a function that adds its subparser to the command line's subparsers and sets
``handler``, a function of the parsed arguments that returns the exit status. The command line
knows only this protocol, not the validation.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from omm_axes.app.cli import make_output_folder

__all__ = ["compare", "paper", "validate", "validate_water"]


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


def validate(commands) -> None:
    parser = commands.add_parser("validate", help="run paper, section 3.3, compare, equilibrium; write report.md")
    parser.add_argument("--quick", action="store_true", help="every part in its quick form (minutes)")
    parser.add_argument("--reuse", action="store_true", help="reuse parts already in the output folder")
    parser.add_argument("--output", type=Path, default=Path("."), help="folder for report.md and its files")
    parser.set_defaults(handler=_run_validate)


def validate_water(commands) -> None:
    parser = commands.add_parser(
        "validate-water", help="rigid water of every openmm.app model: largest stable steps, energy, O-O RDF"
    )
    parser.add_argument("--quick", action="store_true", help="30 molecules, two rungs of 40 steps")
    parser.add_argument("--models", nargs="+", help="water models (default: all that OpenMM ships)")
    parser.add_argument("--output", type=Path, default=Path("."), help="folder for water.json and water.md")
    parser.set_defaults(handler=_run_water)


def _run_water(args: argparse.Namespace) -> int:
    from omm_axes_validation import water as part

    make_output_folder(args.output)
    return part.write(args.output, quick=args.quick, models=args.models)


def _run_paper(args: argparse.Namespace) -> int:
    from omm_axes_validation import paper as part

    make_output_folder(args.output)
    return part.write(args.output, quick=args.quick)


def _run_compare(args: argparse.Namespace) -> int:
    from omm_axes_validation import compare as part

    make_output_folder(args.output)
    return part.write(args.output, quick=args.quick)


def _run_validate(args: argparse.Namespace) -> int:
    from omm_axes_validation import report

    make_output_folder(args.output)
    return report.write(args.output, quick=args.quick, reuse=args.reuse)
