"""Atomic file writes for the whole project: a killed process leaves the old file or the new one.

Each helper writes into a fresh temporary file beside the target (same folder, so the rename
stays on one file system), then renames it over the target with ``os.replace``. On any error
the temporary file is removed and the target is untouched.

    atomic_write_text(folder / "report.md", text)
    atomic_write_json(folder / "summary.json", summary)
    atomic_write(folder / "scene_0.npz", lambda fh: np.savez_compressed(fh, **arrays))
"""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

__all__ = ["atomic_write", "atomic_write_bytes", "atomic_write_json", "atomic_write_text"]


def _temporary(path: Path) -> tuple[Path, int]:
    """A new, exclusively created temporary file beside ``path`` (permissions as open() gives)."""
    while True:
        tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
        try:
            return tmp, os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
        except FileExistsError:  # pragma: no cover - 32 random bits collided
            continue


def atomic_write(path: str | os.PathLike, write: Callable[[IO[bytes]], Any]) -> Path:
    """Call ``write(fh)`` on a temporary binary file, then rename it to ``path``; returns path."""
    path = Path(path)
    tmp, fd = _temporary(path)
    try:
        with os.fdopen(fd, "wb") as fh:
            write(fh)
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)
    return path


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return atomic_write(path, lambda fh: fh.write(data))


def atomic_write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> Path:
    """Write ``text`` to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode(encoding))


def atomic_write_json(path: str | os.PathLike, data: Any, **dumps: Any) -> Path:
    """``json.dumps(data, **dumps)`` plus a newline, written to ``path`` atomically.

    The JSON is built before the file is touched, so unserializable data leaves nothing behind.
    """
    return atomic_write_text(path, json.dumps(data, **dumps) + "\n")
