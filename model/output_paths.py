"""Checks of a command's output paths, made before any work, so that a bad ``--out``
fails at once with one line instead of a traceback after minutes of work.

Used by every command-line tool (``tb.render``, ``model.accuracy``, ``hdl.export``,
``hdl.synth``, ``tb.formal``): ``file_problem`` for a file to write, ``dir_problem``
for a directory to fill. Each returns why the path cannot be written, or ``None``.
``write_atomic`` writes the results so that no file is ever left half written.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

__all__ = ["dir_problem", "file_problem", "write_atomic"]


def _writable_dir(d: Path) -> str | None:
    """Can files be made in the existing directory ``d``?"""
    if not os.access(d, os.W_OK | os.X_OK):
        return f"cannot write in {d}"
    try:  # access() says yes to root everywhere (and of /proc): try a file, then drop it
        with tempfile.TemporaryFile(dir=d):
            pass
    except OSError as exc:
        return f"cannot write in {d} ({exc.strerror})"
    return None


def _creatable(path: Path) -> str | None:
    """Can ``path`` be made: is its nearest existing ancestor a directory that can hold
    new entries? Nothing is left behind."""
    parent = path.parent
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        return f"{parent} is not a directory"
    return _writable_dir(parent)


def file_problem(path: Path) -> str | None:
    """Why the file ``path`` cannot be (over)written, or None."""
    path = Path(path)
    if path.is_dir():
        return "is a directory"
    if path.exists():
        if not os.access(path, os.W_OK):
            return "is not writable"
        return _creatable(path)  # written atomically: a temporary file beside it
    return _creatable(path)


def dir_problem(path: Path) -> str | None:
    """Why files cannot be written into the directory ``path`` (made if missing), or
    None."""
    path = Path(path)
    if path.exists():
        if not path.is_dir():
            return "is not a directory"
        return _writable_dir(path)
    return _creatable(path)


def write_atomic(outputs: dict[Path, bytes]) -> None:
    """Write every file under a temporary name in its own directory, then rename each
    into place: a failure or an interrupt leaves no file half written."""
    temps = {}
    umask = os.umask(0)
    os.umask(umask)
    try:
        for path, data in outputs.items():
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
            temps[path] = Path(tmp)
            with os.fdopen(fd, "wb") as f:
                f.write(data)
            os.chmod(tmp, 0o666 & ~umask)       # as open() would make it, not mkstemp's 0600
        for path, tmp in temps.items():
            tmp.replace(path)
    finally:
        for tmp in temps.values():
            tmp.unlink(missing_ok=True)
