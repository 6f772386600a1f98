"""Output folders of ``omm-axes run``: written under a unique temporary name, renamed when complete.

A run with ``--output X`` writes into ``X.partial-<random>`` beside ``X`` (a name no other run
and no folder of the user's can have, made by :func:`tempfile.mkdtemp`) and, when complete,
renames it to ``X`` in one atomic step; so ``X`` is never half-written and nothing that this run
did not create is ever deleted. Everything that can be checked is checked before the run starts
(:func:`check_output`): ``X`` is not a file and not a non-empty folder, its nearest existing
parent is a writable folder. If another run took ``X`` meanwhile, the results go to the first
free ``X.1``, ``X.2``, ... instead (:meth:`OutputFolder.finish` says where).

While a run writes into its temporary folder it holds an exclusive lock on the folder's
``run.json`` (the settings of the run, the ones a resumed run takes), so that two processes
never write into one folder.
"""

from __future__ import annotations

import errno
import fcntl
import os
import shutil
import tempfile
from pathlib import Path
from typing import IO

__all__ = ["LOCK_FILE", "OutputFolder", "check_output"]

#: The file of an in-progress folder that holds the run's settings and its lock.
LOCK_FILE = "run.json"


def _nearest_existing(path: Path) -> Path:
    while not os.path.lexists(path) and path != path.parent:
        path = path.parent
    return path


def check_output(folder: Path) -> None:
    """Raise a one-line ValueError if a run could not write ``folder``; nothing is created.

    Checks that ``folder`` is not a file, is empty if it exists and is not a mount point, and
    that its nearest existing parent is a folder in which this process may create entries (the
    temporary folder goes beside ``folder``).
    """
    if folder.is_file() or (os.path.lexists(folder) and not folder.is_dir()):
        raise ValueError(f"output {folder} is a file, not a folder; choose another --output or remove the file")
    if folder.is_dir():
        if any(folder.iterdir()):
            raise ValueError(f"output folder {folder} exists and is not empty; choose another or remove it")
        if os.path.ismount(folder):
            raise ValueError(
                f"output folder {folder} is a mount point and cannot be renamed onto; choose a folder in it"
            )
    parent = _nearest_existing(folder.absolute().parent)
    if not parent.is_dir():
        raise ValueError(
            f"cannot create output folder {folder}: {parent} is a file, not a folder; choose another --output"
        )
    if not os.access(parent, os.W_OK | os.X_OK):
        where = "" if parent == folder.absolute().parent else f" (the nearest existing parent of {folder})"
        raise ValueError(
            f"cannot write in {parent}{where}: the run writes beside {folder.name} under a temporary name and "
            "renames it when complete; choose an --output in a folder you may write to"
        )


class OutputFolder:
    """The temporary folder of one run and its final name.

    Parameters
    ----------
    final : Path
        The folder the results go to when complete (``--output``).
    partial : Path, optional
        An existing in-progress folder to continue (a resumed run); without it a new one is made
        beside ``final`` (after :func:`check_output`).
    """

    def __init__(self, final: Path, partial: Path | None = None):
        self.final = final
        self.created: list[Path] = []
        self._lock: IO[str] | None = None
        if partial is not None:
            self.partial = partial
            self.resumed = True
            return
        self.resumed = False
        check_output(final)
        missing = []
        parent = final.absolute().parent
        while not parent.exists():
            missing.append(parent)
            parent = parent.parent
        try:
            for path in reversed(missing):
                path.mkdir()
                self.created.append(path)
            self.partial = Path(tempfile.mkdtemp(prefix=f"{final.name}.partial-", dir=final.parent))
            umask = os.umask(0)
            os.umask(umask)
            self.partial.chmod(0o777 & ~umask)  # mkdtemp's 0700 would make the results private
        except OSError as error:
            self._remove_created_parents()
            raise ValueError(f"cannot create output folder {final}: {error.strerror or error}") from None

    def path(self, name: str) -> Path:
        """A file of the folder being written."""
        return self.partial / name

    def lock(self, settings_text: str | None = None) -> None:
        """Hold the folder's lock for this process; write ``settings_text`` into ``run.json`` first if given.

        Raises a one-line ValueError if another process holds it.
        """
        path = self.path(LOCK_FILE)
        if settings_text is not None:
            temporary = self.path(LOCK_FILE + ".tmp")
            temporary.write_text(settings_text)
            os.replace(temporary, path)
        stream = open(path)  # held open: the lock lasts until the run ends
        try:
            fcntl.flock(stream, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            stream.close()
            raise ValueError(
                f"{self.partial} is being written by another omm-axes run; wait for it to end or resume another folder"
            ) from None
        self._lock = stream

    def unlock(self) -> None:
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def finish(self, internal: tuple[str, ...] = ()) -> Path:
        """Remove the ``internal`` files, rename the folder to its final name; returns where the results are.

        If ``final`` was taken meanwhile (another run finished first into it), the results go to
        the first free ``final.1``, ``final.2``, ...; if renaming fails otherwise, they stay in the
        temporary folder. The caller tells the user when the place returned is not ``final``.
        """
        for name in internal:
            self.path(name).unlink(missing_ok=True)
        self.path(LOCK_FILE + ".tmp").unlink(missing_ok=True)
        self.unlock()
        candidates = [self.final] + [self.final.with_name(f"{self.final.name}.{n}") for n in range(1, 1000)]
        for target in candidates:
            if os.path.lexists(target) and not (target.is_dir() and not any(target.iterdir())):
                continue
            try:
                os.rename(self.partial, target)  # atomic; onto a missing or empty folder only
            except OSError as error:
                if error.errno in (errno.ENOTEMPTY, errno.EEXIST, errno.ENOTDIR, errno.EISDIR):
                    continue  # taken between the look and the rename
                return self.partial
            return target
        return self.partial

    def keep_incomplete(self) -> Path:
        """Unlock and rename the folder of an interrupted run to ``final.incomplete`` (or the first free
        ``final.incomplete.N``); a folder already so named stays. Returns where it is (the temporary
        folder if renaming fails)."""
        self.unlock()
        name = f"{self.final.name}.incomplete"
        if self.partial.name == name or self.partial.name.startswith(name + "."):
            return self.partial
        candidates = [self.final.with_name(name)] + [self.final.with_name(f"{name}.{n}") for n in range(1, 1000)]
        for target in candidates:
            if os.path.lexists(target):
                continue
            try:
                os.rename(self.partial, target)
            except OSError as error:
                if error.errno in (errno.ENOTEMPTY, errno.EEXIST, errno.ENOTDIR, errno.EISDIR):
                    continue
                return self.partial
            self.partial = target
            return target
        return self.partial

    def abandon(self) -> None:
        """Remove what this run created (never a folder it resumed)."""
        self.unlock()
        if not self.resumed:
            shutil.rmtree(self.partial, ignore_errors=True)
            self._remove_created_parents()

    def _remove_created_parents(self) -> None:
        for path in reversed(self.created):
            try:
                path.rmdir()
            except OSError:
                break  # something else was put there meanwhile: leave it
        self.created = []
