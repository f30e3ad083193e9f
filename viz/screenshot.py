"""Headless pictures of a static review page with Chromium (software WebGL).

The command is the one that renders Meshcat's static export reliably: SwiftShader WebGL
through ``--enable-unsafe-swiftshader`` (``--use-gl=swiftshader`` gives a blank page), a
virtual-time budget so the page finishes drawing, and a throw-away profile. Debian and
Ubuntu: ``apt-get install -y chromium`` (as root, or with sudo).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import tempfile
from pathlib import Path

from atomic_io import atomic_path
from errors import PipelineError

#: How to install the browser, named in every error about it.
INSTALL_HINT = "install it with `sudo apt-get install -y chromium` (Debian/Ubuntu; the package is `chromium`)"
#: Environment variable naming a Chromium (or Chrome) executable to use instead of the PATH's.
CHROMIUM_ENV = "REVIEW_CHROMIUM"
_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome")


class ChromiumError(PipelineError):
    """Chromium is missing, or it did not write the picture."""


def find_chromium() -> Path:
    """The Chromium executable: ``$REVIEW_CHROMIUM``, else the first of chromium, chromium-browser,
    google-chrome on the PATH.

    Raises:
        ChromiumError: none found (the message says how to install it).
    """
    given = os.environ.get(CHROMIUM_ENV)
    if given:
        path = shutil.which(given)
        if path is None:
            raise ChromiumError(f"${CHROMIUM_ENV}={given!r} is not an executable; unset it or {INSTALL_HINT}")
        return Path(path)
    for name in _NAMES:
        path = shutil.which(name)
        if path:
            return Path(path)
    raise ChromiumError(f"--png needs Chromium, which is not installed: {INSTALL_HINT}, "
                        f"or point ${CHROMIUM_ENV} at a Chrome executable")


def chromium_command(chromium: Path, page: Path, png: Path, profile: Path, size: tuple[int, int],
                     budget_ms: int) -> list[str]:
    """The headless screenshot command line (``size`` in pixels, ``budget_ms`` virtual time)."""
    return [str(chromium), "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
            "--disable-quic", "--no-first-run", "--disable-background-networking", "--disable-component-update",
            "--disable-sync", "--hide-scrollbars", f"--user-data-dir={profile}", f"--window-size={size[0]},{size[1]}",
            f"--virtual-time-budget={budget_ms}", f"--screenshot={png}", page.resolve().as_uri()]


def screenshot(page: str | os.PathLike, png: str | os.PathLike, size: tuple[int, int] = (1024, 768),
               budget_ms: int = 5000, timeout: float = 90.0, overwrite: bool = False) -> Path:
    """Render ``page`` (an HTML file) headlessly and write the picture to ``png`` atomically.

    Args:
        page: the HTML file.
        png: the PNG to write.
        size: (width, height) pixels.
        budget_ms: ms of virtual time the page gets to draw.
        timeout: s of real time before Chromium is stopped.
        overwrite: replace an existing ``png``.

    Raises:
        ChromiumError: Chromium missing, timed out, or wrote no picture (its output quoted).
        OutputExistsError: ``png`` exists and ``overwrite`` is False.
    """
    chromium = find_chromium()
    with atomic_path(png, overwrite) as tmp, tempfile.TemporaryDirectory(prefix="review-chromium-") as profile:
        cmd = chromium_command(chromium, Path(page), tmp, Path(profile), size, budget_ms)
        # its own process group, so that a timeout stops Chromium's helper processes too
        proc = subprocess.Popen(cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True, start_new_session=True)
        try:
            _, stderr = proc.communicate(timeout=timeout)
        except BaseException as exc:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
            if isinstance(exc, subprocess.TimeoutExpired):
                raise ChromiumError(f"Chromium took more than {timeout:.0f} s to render {page}; "
                                    f"command: {' '.join(cmd)}") from exc
            raise
        try:  # a helper Chromium left behind
            os.killpg(proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        if not tmp.is_file() or tmp.stat().st_size == 0:
            tail = "\n".join((stderr or "").strip().splitlines()[-8:])
            raise ChromiumError(f"Chromium wrote no picture of {page} (exit status {proc.returncode}); "
                                f"its last messages:\n{tail}")
    return Path(png)
