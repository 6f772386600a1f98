"""Pages written at build time: the API reference from the packages, the results from validation/results.

Both are regenerated on every build into ``docs/_generated`` (not tracked), so a renamed module, a new
export or a new measurement shows up without editing the docs, and no figure is copied by hand.
"""

from __future__ import annotations

import ast
import importlib
import inspect
import pkgutil
import re
import shutil
from pathlib import Path
from typing import Any

DOCS = Path(__file__).resolve().parent.parent
ROOT = DOCS.parent
GENERATED = DOCS / "_generated"
RESULTS = ROOT / "validation" / "results"

#: Packages documented through their ``__all__``, in this order; an object already documented under an
#: earlier name is linked to, not described twice.
EXPORTING = [
    ("omm_axes", "The top-level package: the integrators, the rigid bodies and the force backends."),
    ("omm_axes.openmm", "The OpenMM adapter."),
    ("omm_axes.analysis", "Analysis of trajectories."),
    ("omm_axes.forces", "Force backends."),
]
#: Packages documented module by module, as their modules are found.
WALKED = [
    ("omm_axes.models", "Models: the paper's propane and boxes of water."),
    ("omm_axes.core", "The numerical core; it never imports OpenMM."),
]

#: Titles of the results files that do not begin with a heading of their own.
RESULT_TITLES = {
    "bench": "Speed: steps per second against OpenMM",
    "bench_ensembles": "Speed of each ensemble",
    "bench_intervals": "Speed per call of step(K)",
    "bench_reference16": "Speed on the Reference platform, 16 molecules",
    "bench_slope": "Scaling of the time per step",
    "paper": "The paper's Tables 2 and 3",
    "section33": "Section 3.3: the 2-D example",
    "stability": "Largest stable steps",
    "sweep_speedup": "Sweeps: speed-up with workers, 16 molecules",
    "sweep_speedup_2000": "Sweeps: speed-up with workers, 2000 molecules",
    "thermostats": "Thermostats and NVE (2000 molecules)",
    "thermostats_250_pv": "Thermostats and NVE (250 molecules, physical-validation)",
    "npt": "NPT (2000 molecules)",
    "npt_250": "NPT (250 molecules)",
    "npt_andersen_54": "NPT with the Andersen thermostat (54 molecules)",
    "report": "The validation report",
}


def _heading(text: str, mark: str) -> str:
    return f"{text}\n{mark * len(text)}\n\n"


def _directive(obj: Any) -> str:
    if inspect.isclass(obj):
        return "autoexception" if issubclass(obj, BaseException) else "autoclass"
    if inspect.isfunction(obj) or inspect.isbuiltin(obj):
        return "autofunction"
    return "autodata"


def _describe(module: str, name: str, obj: Any, documented: dict[int, str]) -> str:
    """The directive describing ``module.name``, or a line pointing to where ``obj`` is already described."""
    target = f"{module}.{name}"
    if (inspect.isclass(obj) or callable(obj)) and id(obj) in documented:
        return f"``{name}``: the same object as :py:obj:`{documented[id(obj)]}`.\n\n"
    directive = _directive(obj)
    if directive != "autodata":
        documented[id(obj)] = target
    options = "   :members:\n" if directive in ("autoclass", "autoexception") else ""
    if directive == "autodata":
        options = "   :no-value:\n"
    return f".. {directive}:: {target}\n{options}\n"


def _public_names(module: Any) -> list[str]:
    names = getattr(module, "__all__", None)
    if names is not None:
        return list(names)
    return sorted(
        name
        for name, obj in vars(module).items()
        if not name.startswith("_")
        and (inspect.isclass(obj) or inspect.isfunction(obj))
        and getattr(obj, "__module__", None) == module.__name__
    )


def write_api() -> list[str]:
    """One page per package under ``_generated/api``; returns their names."""
    folder = GENERATED / "api"
    folder.mkdir(parents=True, exist_ok=True)
    documented: dict[int, str] = {}
    pages = []
    for package, summary in EXPORTING:
        module = importlib.import_module(package)
        text = _heading(f"``{package}``", "=") + f"{summary}\n\n"
        text += f".. automodule:: {package}\n\n"
        for name in module.__all__:
            text += _describe(package, name, getattr(module, name), documented)
        pages.append(_write(folder / f"{package}.rst", text))
    for package, summary in WALKED:
        root = importlib.import_module(package)
        text = _heading(f"``{package}``", "=") + f"{summary}\n\n.. automodule:: {package}\n\n"
        modules = sorted(
            info.name
            for info in pkgutil.walk_packages(root.__path__, prefix=f"{package}.")
            if not any(part.startswith("_") for part in info.name.split("."))
        )
        for name in modules:
            module = importlib.import_module(name)
            text += _heading(f"``{name}``", "-") + f".. automodule:: {name}\n\n"
            for member in _public_names(module):
                text += _describe(name, member, getattr(module, member), documented)
        pages.append(_write(folder / f"{package}.rst", text))
    return pages


def _title(markdown: str, stem: str) -> tuple[str, str]:
    """(title, body): the file's own first-level heading if it opens with one, else a title for it."""
    first, _, rest = markdown.partition("\n")
    if first.startswith("# "):
        return first[2:].strip(), rest
    return RESULT_TITLES.get(stem, stem.replace("_", " ")), markdown


def write_results() -> list[str]:
    """One page per ``validation/results/*.md``, with the figures it shows and those named after it."""
    folder = GENERATED / "results"
    if folder.exists():
        shutil.rmtree(folder)
    folder.mkdir(parents=True)
    sources = sorted(RESULTS.glob("*.md"))
    stems = [path.stem for path in sources]
    shown = set()
    for path in sources:
        shown |= set(re.findall(r"\]\(([^)\s]+\.png)\)", path.read_text()))
    figures: dict[str, list[str]] = {stem: [] for stem in stems}
    unclaimed = []
    for figure in sorted(RESULTS.glob("*.png")):
        if figure.name in shown:
            continue
        owners = [stem for stem in stems if figure.stem == stem or figure.stem.startswith(stem + "_")]
        if owners:
            figures[max(owners, key=len)].append(figure.name)
        else:
            unclaimed.append(figure.name)
    for path in RESULTS.iterdir():
        if path.is_file() and path.suffix in (".png", ".json", ".txt"):
            shutil.copy2(path, folder / path.name)
    pages = []
    for path in sources:
        title, body = _title(path.read_text(), path.stem)
        text = f"# {title}\n\nFrom `validation/results/{path.name}`, as the validation wrote it.\n\n"
        (folder / f"{path.stem}.part.md").write_text(body)
        text += f"```{{include}} {path.stem}.part.md\n```\n"
        for figure in figures[path.stem]:
            text += f"\n![{figure}]({figure})\n"
        pages.append(_write(folder / f"{path.stem}.md", text))
    if unclaimed:
        text = "# Other figures\n\nFigures of `validation/results` that no results file shows.\n"
        text += "".join(f"\n## {name}\n\n![{name}]({name})\n" for name in unclaimed)
        pages.append(_write(folder / "other_figures.md", text))
    return pages


#: The layers, top of the import graph last; each row of the generated table is a module in one of these folders.
LAYERS = [
    ("omm_axes", "omm_axes"),
    ("omm_axes/core", "omm_axes.core"),
    ("omm_axes/core/schemes", "omm_axes.core.schemes"),
    ("omm_axes/core/kernels", "omm_axes.core.kernels"),
    ("omm_axes/forces", "omm_axes.forces"),
    ("omm_axes/openmm", "omm_axes.openmm"),
    ("omm_axes/models", "omm_axes.models"),
    ("omm_axes/analysis", "omm_axes.analysis"),
    ("omm_axes/app", "omm_axes.app"),
    ("validation", "omm_axes_validation"),
]


def _summary(path: Path) -> str:
    """The first sentence-line of a module's docstring, read without importing it."""
    docstring = ast.get_docstring(ast.parse(path.read_text())) or ""
    return docstring.strip().split("\n\n")[0].replace("\n", " ").replace("|", "\\|") or "(no docstring)"


def write_modules() -> None:
    """``_generated/modules.md``: every module of each layer with the first paragraph of its docstring."""
    text = ""
    for folder, package in LAYERS:
        text += f"### `{folder}/`\n\n| module | what it holds |\n|---|---|\n"
        for path in sorted((ROOT / folder).glob("*.py")):
            name = package if path.stem == "__init__" else f"{package}.{path.stem}"
            text += f"| `{name}` | {_summary(path)} |\n"
        text += "\n"
    _write(GENERATED / "modules.part.md", text)


def _write(path: Path, text: str) -> str:
    path.write_text(text)
    return path.stem


def generate(app: Any) -> None:
    GENERATED.mkdir(exist_ok=True)
    write_modules()
    write_api()
    pages = write_results()
    report = [page for page in pages if page == "report"]
    others = [page for page in pages if page != "report"]
    index = "# Validation results\n\n"
    index += (
        "Every page here is a file of `validation/results`, included as the validation wrote it when the "
        "documentation is built; the report assembles the parts, the other pages are the parts and the "
        "runs that the report does not hold.\n\n"
    )
    index += "```{toctree}\n:maxdepth: 1\n\n" + "".join(f"{page}\n" for page in report + others) + "```\n"
    (GENERATED / "results" / "index.md").write_text(index)


#: Inline literals and roles (``x``, :math:`|x|`), left as written; the text between them is plain notation.
_MARKUP = re.compile(r"(``.+?``|:[a-z:]+:`[^`]*`)")


def plain_notation(app: Any, what: str, name: str, obj: Any, options: Any, lines: list[str]) -> None:
    """Read the docstrings' plain-text notation as text, not as reStructuredText markup.

    The docstrings write absolute values and norms as ``|x|`` and ``|u_i.u_j - delta_ij|``, which
    reStructuredText would take for substitution references; the pipes are escaped outside literals and roles.
    A ``#:`` comment of a module-level name that cites the module's References (``[1]_``) names the reference
    in text, as the citation lives in the module's own docstring.
    """
    for index, line in enumerate(lines):
        parts = _MARKUP.split(line)
        line = "".join(part if i % 2 else part.replace("|", "\\|") for i, part in enumerate(parts))
        if what in ("data", "attribute"):
            line = re.sub(r"\[(\d+)\]_", r"[\1]", line)
        lines[index] = line


def setup(app: Any) -> dict[str, Any]:
    app.connect("builder-inited", generate)
    app.connect("autodoc-process-docstring", plain_notation, priority=400)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
