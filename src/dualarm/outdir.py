"""Result directories: the output rule shared by every command that writes one.

A target directory may be

* absent (it is created, and so are missing parent directories),
* an empty directory, or
* a directory that dualarm wrote itself: it carries the marker file
  :data:`MARKER` (JSON: the version, the command and the time it was written).

Anything else (a directory holding other files, a file, a path whose parent
cannot be written) is refused with a :class:`~dualarm.errors.ConfigError`
naming the option *before any work is done*.  The results are written into a
temporary directory beside the target and moved into place at the end, so a
failed or interrupted run leaves the target as it was; a previous dualarm
result is replaced only then.

Usage::

    out = ResultDir(path, command="dualarm run paper --out results/paper")
    out.check()                # before any work: refuses what may not be replaced
    with out.writing() as tmp:   # a temporary directory; moved into place on success
        (tmp / "metrics.json").write_text(...)
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import shutil
import stat
import tempfile
from pathlib import Path

from dualarm.errors import ConfigError

#: the marker file that identifies a directory dualarm wrote
MARKER = ".dualarm-result"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _nearest_existing(p: Path) -> Path:
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


class ResultDir:
    """A result directory under the output rule (see the module's docstring).

    ``path``: the target; ``command``: the command line recorded in the
    marker; ``option``: the name used in error messages (``--out``).
    """

    def __init__(self, path: str | os.PathLike, command: str, option: str = "--out"):
        self.given = str(path)
        self.path = Path(os.path.abspath(os.path.expanduser(str(path))))
        self.command = command
        self.option = option
        self._created_parents: list[Path] = []

    def _error(self, why: str) -> ConfigError:
        return ConfigError(f"{self.option} {self.given}: {why}", self.option, prefix=False)

    def check(self) -> None:
        """Refuse a target that may not be (re)written, before any work is done."""
        p = self.path
        if p.is_symlink() and not p.exists():
            raise self._error("is a broken symbolic link; choose another directory")
        if p.exists():
            if not p.is_dir():
                raise self._error("exists and is not a directory; dualarm never replaces a file")
            try:
                entries = [e.name for e in os.scandir(p)]
            except OSError as exc:
                raise self._error(f"cannot be read ({exc.strerror})") from None
            if entries and MARKER not in entries:
                raise self._error("exists and was not written by dualarm; choose another directory")
            if p == Path(os.path.abspath(os.sep)) or p == Path.home():
                raise self._error("is the root or home directory; choose another directory")
        parent = p.parent
        anchor = _nearest_existing(parent)
        if not anchor.is_dir():
            raise self._error(f"cannot be created: {anchor} is not a directory")
        if not os.access(anchor, os.W_OK | os.X_OK):
            raise self._error(f"cannot be written: no write permission in {anchor}")
        if p.exists() and not os.access(p, os.W_OK | os.X_OK):
            raise self._error("cannot be replaced: no write permission")
        # the real proof: make (and remove) a scratch directory where the results will go
        try:
            probe = tempfile.mkdtemp(prefix=f".{p.name}.check.", dir=anchor)
            os.rmdir(probe)
        except OSError as exc:
            raise self._error(f"cannot be written ({exc.strerror or exc})") from None

    def _make_parents(self) -> None:
        missing = []
        q = self.path.parent
        while not q.exists():
            missing.append(q)
            q = q.parent
        for d in reversed(missing):
            d.mkdir()
            self._created_parents.append(d)

    def _remove_created_parents(self) -> None:
        for d in reversed(self._created_parents):
            with contextlib.suppress(OSError):
                d.rmdir()
        self._created_parents = []

    def _marker_text(self) -> str:
        from dualarm import __version__

        return json.dumps(
            {
                "written_by": "dualarm",
                "version": __version__,
                "command": self.command,
                "time_utc": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            },
            indent=2,
        ) + "\n"

    @contextlib.contextmanager
    def writing(self):
        """Yield a temporary directory; on success move it into place (replacing an earlier result)."""
        self.check()
        p = self.path
        self._make_parents()
        try:
            tmp = Path(tempfile.mkdtemp(prefix=f".{p.name}.", dir=p.parent))
        except BaseException:
            self._remove_created_parents()
            raise
        try:
            yield tmp
            (tmp / MARKER).write_text(self._marker_text(), encoding="utf-8")
            os.chmod(tmp, (stat.S_IRWXU | stat.S_IRWXG | stat.S_IRWXO) & ~_umask())
            self.check()  # the target may have changed while we worked
            old = None
            if p.exists():
                old = Path(tempfile.mkdtemp(prefix=f".{p.name}.old.", dir=p.parent))
                os.replace(p, old / p.name)
            try:
                os.replace(tmp, p)
            except OSError:
                if old is not None:  # put the earlier result back
                    os.replace(old / p.name, p)
                    shutil.rmtree(old, ignore_errors=True)
                raise
            if old is not None:
                shutil.rmtree(old, ignore_errors=True)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            if not p.exists():
                self._remove_created_parents()
            raise


def is_result_dir(path: str | os.PathLike) -> bool:
    """True if ``path`` is a directory dualarm wrote (it carries :data:`MARKER`)."""
    return (Path(path) / MARKER).is_file()
