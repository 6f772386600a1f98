"""Command line: ``omm-axes run`` and ``bench``, and the subcommands that installed packages add (the validation's).

A thin parser over functions that take arguments; each subcommand sets its ``handler``.
"""

from __future__ import annotations

import argparse
import signal
import sys
from importlib.metadata import entry_points
from pathlib import Path

__all__ = ["COMMAND_GROUP", "main", "make_output_folder"]

#: Entry point group of further subcommands: each entry is a function ``add(subparsers)`` that adds
#: its parser and sets ``handler`` (arguments -> exit status) as a default.
COMMAND_GROUP = "omm_axes.commands"


def _progress_printer(stream):
    """A one-line progress bar on a terminal; nothing otherwise."""
    if not stream.isatty():
        return None

    def show(done: int, total: int) -> None:
        width = 30
        filled = int(width * done / total)
        stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total} steps")
        if done == total:
            stream.write("\n")
        stream.flush()

    return show


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit status 2
        self.exit(2, f"{self.prog}: error: {message}\n")


def _add_ensemble_options(parser: argparse.ArgumentParser, default: str, friction: str) -> None:
    """--ensemble, --thermostat, --friction, --pressure, --equilibration: the same for ``run`` and ``water``."""
    parser.add_argument(
        "--ensemble",
        help=f"nve, nvt or npt (default {default}); nvt: the splitting with a rigid-body thermostat, or with "
        "--integrator verlet OpenMM's LangevinMiddleIntegrator; npt: the same with OpenMM's MonteCarloBarostat "
        "(not on the numpy platform). A System's own barostat makes the run npt and its AndersenThermostat nvt; "
        "an --ensemble that contradicts them is refused",
    )
    parser.add_argument(
        "--thermostat",
        help="langevin (friction on centre-of-mass and angular momenta) or csvr (Bussi's stochastic velocity "
        "rescaling, relaxation time 1/friction); default langevin",
    )
    parser.add_argument("--friction", type=float, help=f"thermostat friction, 1/ps (default {friction})")
    parser.add_argument("--pressure", type=float, help="npt pressure, bar (default: the System's barostat's, else 1)")
    parser.add_argument(
        "--equilibration",
        type=int,
        metavar="STEPS",
        help="nvt, npt: steps at the start left out of the mean temperature, volume and density and their block "
        "errors (default: a fifth of --steps); the trajectory and energies.csv keep them",
    )


def _ensemble_settings(args: argparse.Namespace) -> dict:
    """The ``PropaneRun`` fields of the ensemble options (None: the run's default, see ``PropaneRun.resolved``)."""
    return {
        "ensemble": args.ensemble,
        "thermostat": args.thermostat,
        "friction": args.friction,
        "pressure": args.pressure,
        "equilibration_steps": args.equilibration,
    }


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="omm-axes", description="Principal-axis rigid-body MD (Perram & Petersen) for OpenMM.")
    commands = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    run = commands.add_parser(
        "run",
        help="NVE, NVT or NPT run of a BCC propane box, or of your own System (--system, --state); prints the "
        "figures of its ensemble",
        description="Runs a BCC box of rigid propane (the paper's model; the options marked 'propane') or your own "
        "OpenMM System (--system, --state) with the principal-axis integrator or OpenMM's Verlet, and prints the "
        "figures that mean something in its ensemble: energy conservation in NVE, the mean temperature (and in "
        "NPT volume and density) with block errors after the equilibration in NVT and NPT.",
    )
    run.add_argument(
        "--cells", type=_positive_int, default=2, help="propane: BCC cells per edge, 2*cells^3 molecules (2: 16)"
    )
    run.add_argument(
        "--temperature",
        type=float,
        default=300.0,
        help="initial (where the start has no velocities) and NVT, NPT heat-bath temperature, K (default 300)",
    )
    run.add_argument("--density", type=float, default=2.5, help="propane: molecules per nm^3 (default 2.5, Table 1)")
    run.add_argument("--seed", type=int, default=0, help="random seed of orientations and velocities")
    run.add_argument("--cutoff", type=float, default=0.9, help="propane: Lennard-Jones cutoff, nm (default 0.9)")
    run.add_argument(
        "--switch-distance",
        type=float,
        default=0.6,
        help="propane: switching starts here, nm (default 0.6); <= 0: none",
    )
    run.add_argument(
        "--image-sum", action="store_true", help="propane on the numpy platform: sum all periodic images (any cutoff)"
    )
    run.add_argument(
        "--platform",
        help="numpy (double-precision NumPy forces; the default for propane) or an OpenMM platform (CPU: the "
        "default with --system)",
    )
    run.add_argument(
        "--integrator",
        help="paper, splitting, rk5, rk4, or verlet (OpenMM, with constraints); default paper in NVE, "
        "splitting in NVT",
    )
    _add_ensemble_options(run, "nve, or what the System's barostat or AndersenThermostat make it", "1")
    run.add_argument("--form", help="lagrangian (default) or hamiltonian; not with --integrator verlet")
    run.add_argument(
        "--no-correction",
        action="store_true",
        help="switch the section-4 correction off; not with --integrator verlet",
    )
    run.add_argument("--timestep", type=float, default=2.1, help="timestep, fs (default 2.1)")
    run.add_argument(
        "--start-timestep",
        type=float,
        help="propane on the numpy platform, paper scheme: RK5 start step, fs (default 0.52)",
    )
    run.add_argument("--steps", type=_positive_int, default=1000, help="number of steps (default 1000)")
    run.add_argument("--report-interval", type=_positive_int, default=10, help="steps between reports and frames")
    run.add_argument(
        "--output",
        type=Path,
        help="write topology.pdb, trajectory.dcd, energies.csv, summary.json, ... here (a new or empty folder; "
        "npt adds npt.png). The run writes into OUTPUT.partial-<random> beside it and renames that to OUTPUT when "
        "complete (to OUTPUT.1, ... if another run took OUTPUT meanwhile); an interrupted run (Ctrl-C, SIGTERM) "
        "keeps what it wrote, to its last report, in OUTPUT.incomplete. trajectory.dcd has a frame per row of "
        "energies.csv, frame 0 the start; each molecule is whole and wrapped into the box by its centre of mass",
    )
    run.add_argument(
        "--checkpoint-interval",
        type=_positive_int,
        metavar="N",
        help="with --output: save a checkpoint every N steps (a multiple of --report-interval) into the "
        "in-progress folder, whose path is printed at the start; a run stopped or killed is continued with --resume",
    )
    run.add_argument(
        "--resume",
        type=Path,
        metavar="FOLDER",
        help="continue a run with checkpoints from its folder, OUTPUT.incomplete after an interruption or "
        "OUTPUT.partial-<random> (printed at its start) after a kill, with its settings, from its last checkpoint; "
        "the result is that of an uninterrupted run",
    )
    run.add_argument("--system", type=Path, help="run this System (OpenMM XML from XmlSerializer) instead of propane")
    run.add_argument("--state", type=Path, help="with --system: the start (a State's XML: positions, box, velocities)")
    run.add_argument("--pdb", type=Path, help="with --system: a PDB of the same atoms, for the trajectory's names")
    water = commands.add_parser(
        "water",
        help="NVT (default), NPT or NVE run of a box of rigid water built with Modeller (PME)",
        description="Builds and minimizes a box of rigid water with Modeller (PME), draws velocities at --temperature "
        "and runs it, by default in NVT at that temperature with a Langevin friction of 10/ps (a minimized box "
        "started at T cools by tens of K as it relaxes; in NVE it stays there); the mean temperature after the "
        "equilibration is printed with its block error.",
    )
    water.add_argument(
        "--model", default="tip4pew", help="an openmm.app water model: tip3p, spce, tip4pew, opc, tip5p, ..."
    )
    water.add_argument("--molecules", type=_positive_int, default=216, help="water molecules (default 216)")
    water.add_argument("--ion-pairs", type=int, default=0, help="Na+/Cl- pairs added (default 0)")
    water.add_argument(
        "--temperature",
        type=float,
        default=300.0,
        help="initial and (NVT, NPT) heat-bath temperature, K (default 300)",
    )
    water.add_argument("--seed", type=int, default=0, help="random seed of the velocities")
    water.add_argument("--platform", default="CPU", help="OpenMM platform (default CPU)")
    water.add_argument(
        "--integrator",
        default="splitting",
        help="splitting (default: stable to 4 fs on water), paper (to 1 fs), rk5, rk4, or verlet (with SETTLE)",
    )
    water.add_argument("--timestep", type=float, default=2.0, help="timestep, fs (default 2.0)")
    water.add_argument("--steps", type=_positive_int, default=1000, help="number of steps (default 1000)")
    water.add_argument("--report-interval", type=_positive_int, default=10, help="steps between reports and frames")
    _add_ensemble_options(
        water,
        "nvt",
        "10 for water: it brings the minimized box, which cools as it relaxes, back to --temperature within "
        "about 0.3 ps",
    )
    water.add_argument("--output", type=Path, help="write the run's files here, as omm-axes run --output does")
    water.set_defaults(handler=_water)
    peptide = commands.add_parser(
        "peptide", help="write alanine dipeptide (amber14, HBonds) as system.xml, state.xml, peptide.pdb for run"
    )
    peptide.add_argument("--solvent", default="tip3p", choices=["tip3p", "tip4pew"], help="water model (tip3p)")
    peptide.add_argument("--waters", type=_positive_int, default=650, help="waters added (default 650)")
    peptide.add_argument("--hydrogen-mass", type=float, help="hydrogen mass repartitioning, dalton (e.g. 4)")
    peptide.add_argument("--output", type=Path, default=Path("."), help="folder for the three files")
    peptide.set_defaults(handler=_peptide)
    bench = commands.add_parser("bench", help="steps/s of this integrator beside OpenMM's, interleaved, in one run")
    bench.add_argument("--molecules", type=_positive_int, nargs="+", default=[16, 250, 2000, 8192])
    bench.add_argument(
        "--contenders",
        nargs="+",
        default=["force", "verlet", "paper", "paper_numpy", "splitting", "splitting_numpy", "rk4", "numpy"],
        help="force, verlet, numpy, or a scheme (paper, splitting, rk5, rk4) with _numpy for the NumPy path, "
        "_native for the compiled plugin (splitting, paper, axis_langevin, axis_csvr), and @K for calls of step(K)",
    )
    bench.add_argument("--platform", default="CPU", help="OpenMM platform (default CPU)")
    bench.add_argument("--repetitions", type=_positive_int, default=3)
    bench.add_argument("--seconds", type=float, default=2.0, help="timed duration of each measurement")
    bench.add_argument("--output", type=Path, default=Path("."), help="folder for bench.json and bench.png")
    bench.add_argument(
        "--no-compile-time", action="store_true", help="skip timing the kernels' compilation (two extra processes)"
    )
    run.set_defaults(handler=_run)
    bench.set_defaults(handler=_bench)
    from omm_axes.app.sweep import add_command as add_sweep

    add_sweep(commands)
    for entry in entry_points(group=COMMAND_GROUP):
        entry.load()(commands)
    return parser


def make_output_folder(folder: Path) -> None:
    """Create ``folder`` (and its parents) or raise a one-line ValueError."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise ValueError(f"cannot create output folder {folder}: {error.strerror or error}") from None


def _peptide(args: argparse.Namespace) -> int:
    from omm_axes.models.peptide import write_peptide_files

    make_output_folder(args.output)
    written = write_peptide_files(args.output, args.solvent, n_waters=args.waters, hydrogen_mass=args.hydrogen_mass)
    print(f"wrote {', '.join(str(path) for path in written)}; run it with omm-axes run --system --state --pdb")
    return 0


def _bench(args: argparse.Namespace) -> int:
    from omm_axes.app.benchmark import run_benchmark, write_results
    from omm_axes.openmm.forces import available_platforms

    if args.platform not in available_platforms():
        raise ValueError(
            f"--platform: unknown platform {args.platform!r}; available: {', '.join(available_platforms())}"
        )
    make_output_folder(args.output)
    result = run_benchmark(
        args.molecules,
        args.contenders,
        args.platform,
        args.repetitions,
        args.seconds,
        _progress_printer(sys.stderr),
        compile_time=not args.no_compile_time,
    )
    write_results(result, args.output)
    print(f"{'contender':>16} {'molecules':>9} {'steps/s':>10} {'evals/s':>10} {'ms/step':>9} {'peak MB':>8}")
    for run in sorted(result["runs"], key=lambda r: (r["molecules"], r["contender"])):
        print(
            f"{run['contender']:>16} {run['molecules']:9d} {run['steps_per_s']:10.1f} "
            f"{run['force_evals_per_s']:10.1f} {run['time_per_step_ms']:9.3f} {run['peak_rss_mb']:8.0f}"
        )
    for row in result["ratios"]:
        parts = [f"{key} = {value:.3f}" for key, value in row.items() if key != "molecules"]
        print(f"N = {row['molecules']}: " + ", ".join(parts))
    if result.get("compile"):
        print(
            f"kernels: compiled in {result['compile']['compile_s']:.1f} s, loaded from the cache in "
            f"{result['compile']['cached_s']:.2f} s"
        )
    print(f"wrote {args.output / 'bench.json'} and {args.output / 'bench.png'}")
    return 0


def _notice(line: str) -> None:
    print(f"omm-axes run: {line}", file=sys.stderr, flush=True)


#: Options of ``run`` that a resumed run takes from its folder instead.
_SETTING_OPTIONS = (
    "cells temperature density seed cutoff switch_distance image_sum platform integrator form no_correction "
    "timestep start_timestep steps report_interval output checkpoint_interval system state pdb ensemble thermostat "
    "friction pressure equilibration"
).split()


#: Options of ``run`` that make the propane box; a --system run refuses them.
_PROPANE_OPTIONS = "cells density cutoff switch_distance image_sum start_timestep".split()


def _water(args: argparse.Namespace) -> int:
    from omm_axes.app.runs import PropaneRun, run_propane

    settings = PropaneRun(
        temperature=args.temperature,
        seed=args.seed,
        platform=args.platform,
        integrator=args.integrator,
        timestep_fs=args.timestep,
        steps=args.steps,
        report_interval=args.report_interval,
        water=args.model,
        molecules=args.molecules,
        ion_pairs=args.ion_pairs,
        **_ensemble_settings(args),
    )
    result = run_propane(settings, args.output, progress=_progress_printer(sys.stderr), notify=_notice)
    return _report(result, result.folder)


def _run(args: argparse.Namespace) -> int:
    from omm_axes.app.runs import PropaneRun, resume_propane, run_propane

    if args.resume is not None:
        defaults = vars(_parser().parse_args(["run"]))
        changed = [name for name in _SETTING_OPTIONS if getattr(args, name) != defaults[name]]
        if changed:
            dropped = ", ".join("--" + name.replace("_", "-") for name in changed)
            raise ValueError(f"--resume takes the run's settings from its folder: drop {dropped}")
        result = resume_propane(args.resume, progress=_progress_printer(sys.stderr), notify=_notice)
        return _report(result, result.folder)
    if args.system is not None:
        defaults = vars(_parser().parse_args(["run"]))
        propane = [name for name in _PROPANE_OPTIONS if getattr(args, name) != defaults[name]]
        if propane:
            named = ", ".join("--" + name.replace("_", "-") for name in propane)
            raise ValueError(f"{named}: propane options; a --system run takes its forces and size from the System")
    integrator = args.integrator
    if integrator is None and args.ensemble in (None, "nve") and args.system is not None and args.state is not None:
        from omm_axes.app.user_system import default_method  # splitting where the System has flexible parts

        integrator = "splitting" if default_method(args.system, args.state) == "splitting" else None
    if integrator == "verlet" and (args.form is not None or args.no_correction):
        given = [("--form", args.form is not None), ("--no-correction", args.no_correction)]
        flags = [flag for flag, used in given if used]
        raise ValueError(
            f"{' and '.join(flags)} apply to the principal-axis integrators, not to --integrator verlet: drop them"
        )
    if args.checkpoint_interval is not None and args.output is None:
        raise ValueError("--checkpoint-interval saves into the output folder: give --output too")
    ensemble = _ensemble_settings(args)
    platform = args.platform or ("CPU" if args.system is not None else "numpy")
    settings = PropaneRun(
        cells=args.cells,
        temperature=args.temperature,
        density=args.density,
        seed=args.seed,
        cutoff=args.cutoff,
        switch_distance=args.switch_distance if args.switch_distance > 0 else None,
        image_sum=args.image_sum,
        platform=platform,
        integrator=integrator,
        form=args.form or "lagrangian",
        correction=None if args.no_correction else "paper",
        timestep_fs=args.timestep,
        start_timestep_fs=args.start_timestep,
        steps=args.steps,
        report_interval=args.report_interval,
        checkpoint_interval=args.checkpoint_interval,
        **ensemble,
        system=None if args.system is None else str(args.system.absolute()),
        state=None if args.state is None else str(args.state.absolute()),
        pdb=None if args.pdb is None else str(args.pdb.absolute()),
    )
    result = run_propane(settings, args.output, progress=_progress_printer(sys.stderr), notify=_notice)
    return _report(result, result.folder)


def _report(result, folder: Path | None) -> int:
    """Print the figures of a finished run, those of its ensemble; returns the exit status."""
    from omm_axes.app.runs import output_files

    s, stats, found, paper = result.settings, result.statistics, result.diagnostics, result.extra["paper"]
    as_run = result.as_run
    if s.integrator == "verlet":
        integrator = "OpenMM " + (
            "LangevinMiddleIntegrator" if s.thermostat not in (None, "andersen") else "VerletIntegrator"
        )
        integrator += " + constraints"
    else:
        integrator = f"{s.integrator} ({s.form})"
    if s.ensemble != "nve":
        if s.thermostat == "andersen":
            bath = f"the System's AndersenThermostat, {s.friction:g}/ps"
        else:
            bath = f"{s.thermostat}, friction {s.friction:g}/ps" if s.integrator != "verlet" else f"{s.friction:g}/ps"
        integrator += f", {s.ensemble.upper()} at {s.temperature:g} K ({bath})"
        if s.ensemble == "npt":
            pressure = 1.0 if s.pressure is None else s.pressure
            integrator += f" and {pressure:g} bar (MonteCarloBarostat)"
    if result.extra.get("ensemble_from", "").startswith("the System"):
        integrator += f", the ensemble from {result.extra['ensemble_from']}"
    if s.user_system:
        what = f"{Path(s.system).name}" if s.system is not None else f"{s.water} water"
        nonbonded = [force for force in as_run.get("forces", []) if "cutoff_nm" in force]
        forces = ", ".join(
            f"{force['method']} cutoff {force['cutoff_nm']:g} nm"
            + ("" if force.get("switch_distance_nm") is None else f" switched from {force['switch_distance_nm']:g}")
            for force in nonbonded
        )
        first = (
            f"{what}: {result.molecules} molecules (rigid bodies and free particles), {as_run.get('particles')} "
            f"particles, forces of the System" + (f" ({forces})" if forces else "")
        )
    else:
        switch = "none" if s.switch_distance is None else f"{s.switch_distance} nm"
        first = (
            f"propane: {result.molecules} molecules, T0 = {s.temperature} K, cutoff {s.cutoff} nm, switch {switch}"
            + (", image sum" if s.image_sum else "")
        )
    lines = [
        first,
        f"{integrator}, dt = {s.timestep_fs} fs, {s.steps} steps = {result.times[-1]:.4f} ps, "
        f"platform {s.platform} ({result.extra['precision']} precision)",
    ]
    if s.ensemble == "nve":
        lines += [
            f"  energy variation 100*(max-min)/|mean|       {stats['energy_variation_percent']:.3e} %"
            + (f"   (paper: {paper['energy_variation_percent']:g} %)" if paper else ""),
            f"  relative std of E                           {stats['relative_std']:.3e}",
            f"  relative drift of E                         {stats['relative_drift_per_ps']:.3e} per ps",
        ]
    else:
        lines.append(
            f"  after {stats['equilibration_steps']} steps of equilibration, {stats['statistics_samples']} reports, "
            f"errors from {s.blocks} blocks:"
        )
        parts = [
            f"{part} {stats[key + '_mean']:.1f} +- {stats[key + '_error']:.1f} K"
            for part, key in (
                ("translational", "temperature_translational"),
                ("rotational", "temperature_rotational"),
            )
            if key + "_mean" in stats
        ]
        lines.append(
            f"  mean temperature {stats['temperature_mean']:.1f} +- {stats['temperature_error']:.1f} K"
            + (f" ({', '.join(parts)})" if parts else "")
        )
        if s.ensemble == "npt":
            lines.append(
                f"  mean volume {stats['volume_nm3_mean']:.4f} +- {stats['volume_nm3_error']:.4f} nm^3, "
                f"density {stats['density_g_ml_mean']:.4f} +- {stats['density_g_ml_error']:.4f} g/mL"
            )
    if s.integrator == "verlet":
        lines.append(f"  max bond-length error (constraints)         {found['max_constraint_deviation']:.3e} nm")
    else:
        lines += [
            f"  max |u_i.u_j - delta_ij| stored             {found['max_constraint_deviation']:.3e}"
            + (f"   (paper: {paper['max_scalar_product_deviation']:g})" if paper else ""),
            f"  max |u_i.u_j - delta_ij| before correction  {found['max_constraint_deviation_before_correction']:.3e}",
        ]
    lines.append(f"  final temperature {result.extra['temperature_final']:.1f} K; {result.steps_per_s:.0f} steps/s")
    if folder is not None:
        written = [name for name in output_files(s) if (folder / name).exists()]
        lines.append(f"  wrote {folder}/: {', '.join(written)}")
    print("\n".join(lines))
    return 0


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the run is, so that it stops as on Ctrl-C."""


def _stop_on_sigterm(signum, frame) -> None:
    raise _Terminated()


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``omm-axes``; returns the exit status (130 after Ctrl-C, 143 after SIGTERM)."""
    try:
        args = _parser().parse_args(argv)
    except SystemExit as stop:  # usage errors (already printed in one line) and --help
        return int(stop.code or 0)
    previous = None
    if args.command in ("run", "water"):  # their output folders keep what was written when stopped
        try:
            previous = signal.signal(signal.SIGTERM, _stop_on_sigterm)
        except ValueError:  # not the main thread: leave SIGTERM alone
            previous = None
    try:
        return args.handler(args)
    except (ValueError, FloatingPointError, OSError, RuntimeError) as error:
        print(f"omm-axes {args.command}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as stop:
        cause: BaseException | None = stop
        terminated = False
        while cause is not None and not terminated:
            terminated = isinstance(cause, _Terminated)
            cause = cause.__cause__ or cause.__context__
        how = "terminated" if terminated else "interrupted"
        print(f"omm-axes {args.command}: {how}" + (f" {stop}" if str(stop) else ""), file=sys.stderr)
        return 143 if terminated else 130
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":
    sys.exit(main())
