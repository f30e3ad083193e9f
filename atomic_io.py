"""Project files: atomic output (a file is either complete or absent, user data is never
overwritten) and the one reader of the project's JSON documents.

Every writer in the project goes through :func:`atomic_path`: it hands out a temporary path
beside the target (same file system, so the final ``os.replace`` is atomic), and moves the
result into place only when the block finished without error.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

from errors import ConfigError, OutputExistsError


def check_writable(path: str | os.PathLike, overwrite: bool = False) -> Path:
    """Return ``path`` as a Path, refusing an existing target unless ``overwrite``.

    Raises:
        OutputExistsError: ``path`` exists and ``overwrite`` is False.
    """
    target = Path(path)
    if target.exists() and not overwrite:
        raise OutputExistsError(
            f"{target}: already exists; choose another output path or pass --force to replace it"
        )
    return target


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike, overwrite: bool = False, directory: bool = False) -> Iterator[Path]:
    """Yield a temporary path that becomes ``path`` when the block succeeds.

    Args:
        path: final location (a file, or a directory when ``directory`` is True).
        overwrite: replace an existing target; otherwise an existing target is an error.
        directory: the writer produces a directory (a ROS 2 bag); the temporary path does
            not exist yet when yielded, as such writers require.

    On an exception inside the block the temporary output is removed and the target is
    left exactly as it was.
    """
    target = check_writable(path, overwrite)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp_dir = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    tmp = tmp_dir / target.name
    try:
        yield tmp
        if not tmp.exists():
            raise RuntimeError(f"writer produced nothing at {tmp}")
        if target.exists() and target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        os.replace(tmp, target)
    finally:
        shutil.rmtree(tmp_dir, ignore_errors=True)


def write_text_atomic(path: str | os.PathLike, text: str, overwrite: bool = False) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically; returns the path."""
    with atomic_path(path, overwrite) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def read_json(path: str | os.PathLike, what: str, missing_hint: str = "") -> dict:
    """Read a JSON document of the project (``what``: "model file", "trajectory", ...).

    Raises:
        ConfigError: the file is missing (with ``missing_hint``: how to make one), unreadable,
            not JSON, or not a JSON object.
    """
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise ConfigError(f"{p}: no such {what}" + (f"; {missing_hint}" if missing_hint else "")) from exc
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{p}: cannot read the {what} ({exc})") from exc
    if not isinstance(doc, dict):
        raise ConfigError(f"{p}: {what} must be a JSON object, found {type(doc).__name__}")
    return doc
