"""Checks of a command's output paths, made before any work, so that a bad ``--out``
fails at once with one line instead of a traceback after minutes of work.

Used by every command-line tool (``tb.render``, ``model.accuracy``, ``hdl.export``,
``hdl.synth``, ``tb.formal``): ``file_problem`` for a file to write, ``dir_problem``
for a directory to fill. Each returns why the path cannot be written, or ``None``.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

__all__ = ["dir_problem", "file_problem"]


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
