"""Builds the native OpenMM plugin (native/) during ``pip install``; everything else is in pyproject.toml.

The plugin is a CMake project (native/CMakeLists.txt) compiled with the machine's C++ compiler and the
``cmake`` and ``swig`` of the build requirements, against the ``openmm`` wheel. Its libraries and SWIG
module go into ``omm_axes/_native`` (in place for an editable install). When it cannot be built (no
compiler, a failed build, or ``OMM_AXES_BUILD_NATIVE=0``), the install goes on without it and the Python
backend is used; one line says so, and ``omm_axes/_native/build_log.txt`` holds the build's output.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

ROOT = Path(__file__).resolve().parent


class CMakePlugin(Extension):
    """The plugin as a setuptools extension without sources: CMake builds it."""

    def __init__(self, name: str, source_dir: Path):
        super().__init__(name, sources=[])
        self.source_dir = source_dir


def _compiler() -> str | None:
    for name in (os.environ.get("CXX"), "c++", "g++", "clang++"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


class BuildNativePlugin(build_ext):
    """Configure, build and install the CMake project; never fail the install because of it."""

    def run(self) -> None:
        for extension in self.extensions:
            self.build_extension(extension)

    def _output_dir(self, extension: Extension) -> Path:
        if self.inplace or getattr(self, "editable_mode", False):
            return ROOT.joinpath(*extension.name.split(".")[:-1])
        return Path(self.get_ext_fullpath(extension.name)).resolve().parent

    def build_extension(self, extension: Extension) -> None:
        assert isinstance(extension, CMakePlugin)
        output = self._output_dir(extension)
        output.mkdir(parents=True, exist_ok=True)
        log_path = output / "build_log.txt"
        if os.environ.get("OMM_AXES_BUILD_NATIVE", "1") == "0":
            self._skip("OMM_AXES_BUILD_NATIVE=0")
            return
        missing = [
            name
            for name, found in (
                ("a C++ compiler", _compiler()),
                ("cmake", shutil.which("cmake")),
                ("swig", shutil.which("swig")),
            )
            if not found
        ]
        if missing:
            self._skip(f"no {' and no '.join(missing)} found")
            return
        build_dir = Path(self.build_temp).resolve() / "native"
        build_dir.mkdir(parents=True, exist_ok=True)
        # libOpenMM.so of the environment being installed into (the wheel's, beside this package).
        runtime_lib = Path(sysconfig.get_paths()["purelib"]) / "OpenMM.libs" / "lib"
        configure = [
            "cmake", "-S", str(extension.source_dir), "-B", str(build_dir), "-DCMAKE_BUILD_TYPE=Release",
            f"-DPython3_EXECUTABLE={sys.executable}", f"-DCMAKE_CXX_COMPILER={_compiler()}",
            f"-DOMM_AXES_RUNTIME_OPENMM_LIB={runtime_lib}",
        ]  # fmt: skip
        jobs = str(max(1, min(4, os.cpu_count() or 1)))
        commands = [
            configure,
            ["cmake", "--build", str(build_dir), "--parallel", jobs],
            ["cmake", "--install", str(build_dir), "--prefix", str(output)],
        ]
        with open(log_path, "w") as log:
            for command in commands:
                log.write("$ " + " ".join(command) + "\n")
                log.flush()
                try:
                    subprocess.run(command, check=True, stdout=log, stderr=subprocess.STDOUT)
                except (OSError, subprocess.CalledProcessError) as error:
                    stage = {"--build": "the build", "--install": "the install"}.get(command[1], "cmake's configure")
                    detail = (
                        f"exit status {error.returncode}"
                        if isinstance(error, subprocess.CalledProcessError)
                        else error
                    )
                    self._skip(f"{stage} failed ({detail}; see {log_path})")
                    return
        print(f"omm_axes: built the native OpenMM plugin into {output}")

    def _skip(self, reason: str) -> None:
        print(f"omm_axes: the native plugin is not built ({reason}); the Python backend will be used")

    def copy_extensions_to_source(self) -> None:
        """Nothing to copy: an in-place build installs into the source tree itself."""

    def get_outputs(self) -> list[str]:
        return []

    def get_output_mapping(self) -> dict[str, str]:
        return {}


setup(
    ext_modules=[CMakePlugin("omm_axes._native._omm_axes_native", ROOT / "native")],
    cmdclass={"build_ext": BuildNativePlugin},
)
