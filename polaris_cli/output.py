"""Shared rendering helpers: one JSON document on stdout, or rich for people."""

from __future__ import annotations

import dataclasses
import enum
import json
import math
import os
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from rich.console import Console

from polaris_cli.errors import ParameterError

#: human output; stderr so that ``--json`` stdout stays one clean document
console = Console(stderr=True)


def to_jsonable(obj: Any) -> Any:
    """Numpy arrays, dataclasses, enums and paths as plain JSON values."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: to_jsonable(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return to_jsonable(obj.item())
    if isinstance(obj, enum.Enum):
        return obj.name.lower()
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def print_json(obj: Any) -> None:
    """The one JSON document a ``--json`` command prints."""
    sys.stdout.write(json.dumps(to_jsonable(obj), indent=2) + "\n")


def write_atomic(path: Path | str, data: bytes | str) -> Path:
    """Write ``data`` to ``path`` through a temp file and a rename: never half written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    raw = data.encode() if isinstance(data, str) else data
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        # mkstemp makes the file private (0600); give it what open() would have
        umask = os.umask(0)
        os.umask(umask)
        os.fchmod(fd, 0o666 & ~umask)
        with os.fdopen(fd, "wb") as fh:
            fh.write(raw)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _nearest_existing(path: Path) -> Path:
    p = path.absolute()
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _probe_write(folder: Path, flag: str, path: Path) -> None:
    """Create and remove a file in ``folder``: the only test that root and read-only
    mounts answer honestly (``os.access`` says yes to root)."""

    if not folder.is_dir():
        raise ParameterError(f"{flag} {path}: {folder} is a file, not a folder; choose "
                             "another path")
    try:
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as exc:
        raise ParameterError(f"{flag} {path}: cannot write in {folder} ({exc.strerror}); "
                             "choose a writable place") from None


def check_out_dir(path: Path | str, flag: str = "--out") -> Path:
    """``path`` can be (or become) a folder we write into; exit 2 before any work if not."""

    path = Path(path).expanduser()
    if path.exists() and not path.is_dir():
        raise ParameterError(f"{flag} {path}: is a file; give a folder")
    _probe_write(_nearest_existing(path), flag, path)
    return path


def check_out_file(path: Path | str, flag: str = "--out") -> Path:
    """``path`` can be written as a file (atomically, beside it); exit 2 if not."""

    path = Path(path).expanduser()
    if path.is_dir():
        raise ParameterError(f"{flag} {path}: is a folder; give a file name")
    _probe_write(_nearest_existing(path.parent), flag, path)
    return path


@dataclasses.dataclass
class Operator:
    """The person at a real robot: instructions on stderr (each line starts with
    ``operator:``, so a script can follow them), answers on stdin; with ``yes`` nothing
    is waited for and every question keeps the robot's own verdict."""

    yes: bool = False

    def say(self, text: str) -> None:
        print(f"operator: {text}", file=sys.stderr, flush=True)

    def wait(self, text: str) -> str:
        """Say ``text`` and wait for Enter (not with ``yes``); what was typed."""
        self.say(text)
        if self.yes:
            return ""
        return sys.stdin.readline().strip()

    def confirm(self, question: str) -> bool | None:
        """y/n from the operator; None for no answer (and always with ``yes``)."""
        answer = self.wait(question)
        return {"y": True, "yes": True, "n": False, "no": False}.get(answer.lower())
