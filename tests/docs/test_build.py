"""The documentation site builds with warnings as errors, and its pages are what the docs say they are."""

from __future__ import annotations

import importlib.util
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = ROOT / "docs"
RESULTS = ROOT / "validation" / "results"

_MISSING = [name for name in ("sphinx", "numpydoc", "myst_parser", "furo") if importlib.util.find_spec(name) is None]
needs_sphinx = pytest.mark.skipif(
    bool(_MISSING), reason=f"{', '.join(_MISSING)} not installed; pip install -e '.[docs]' to build the documentation"
)


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> Path:
    """The site built once, by the command of docs/build_docs.sh with the output folder moved to a temporary one."""
    command = shlex.split((DOCS / "examples" / "build_docs.sh").read_text().split("#")[0])
    assert command[:3] == ["python", "-m", "sphinx"] and "-W" in command, command
    output = tmp_path_factory.mktemp("html")
    command = [sys.executable, *command[1:-1], str(output), "--keep-going", "-q"]
    built = subprocess.run(command, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert built.returncode == 0, built.stdout + built.stderr
    assert built.stderr.strip() == "", built.stderr  # -q: warnings are all that would be printed
    return output


@needs_sphinx
def test_the_site_builds_without_warnings(site):
    for page in ["index", "installation", "quickstart", "choosing", "limits", "architecture", "api/index"]:
        assert (site / f"{page}.html").is_file(), page


@needs_sphinx
def test_every_results_file_has_its_page_with_its_figures(site):
    pages = site / "_generated" / "results"
    for source in sorted(RESULTS.glob("*.md")):
        page = (pages / f"{source.stem}.html").read_text()
        # The plain-text cells of each results file's tables appear on its page.
        rows = [line for line in source.read_text().splitlines() if line.startswith("| ") and "---" not in line]
        cells = [cell.strip() for row in rows for cell in row.split("|")[1:-1]]
        plain = [cell for cell in cells if re.fullmatch(r"[\w.+\- ]+", cell)]
        assert plain and all(cell in page for cell in plain[:20]), source.name
    figures = {path.name for path in (site / "_images").iterdir()}
    assert {path.name for path in RESULTS.glob("*.png")} <= figures


@needs_sphinx
def test_the_api_reference_describes_every_public_name(site):
    import omm_axes
    import omm_axes.analysis
    import omm_axes.openmm

    for module in (omm_axes, omm_axes.openmm, omm_axes.analysis):
        page = (site / "_generated" / "api" / f"{module.__name__}.html").read_text()
        for name in module.__all__:
            # Described here, or linked to where an earlier package's page describes the same object.
            described = f'id="{module.__name__}.{name}"' in page
            linked = re.search(rf'{name}</span></code>: the same object as <a class="reference internal"', page)
            assert described or linked, (module.__name__, name)
