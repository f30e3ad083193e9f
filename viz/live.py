"""The live Meshcat viewer: a server on localhost that is always shut down.

``meshcat.Visualizer()`` starts its server in a new session and stops it only through
``atexit``, which a SIGTERM skips (the server is orphaned and keeps its ports); and that
server's web page listens on every network interface. Here the same server is started with
its web and ZeroMQ sockets on 127.0.0.1 only, and stopped by
:meth:`LiveViewer.close`: on leaving the ``with`` block, on Ctrl-C, on SIGTERM and SIGHUP
(turned into KeyboardInterrupt by :func:`signals_as_interrupt`), and on Linux even when this
process is killed (the server gets SIGKILL when its parent dies).
"""

from __future__ import annotations

import contextlib
import ctypes
import io
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from types import FrameType, TracebackType

import meshcat

from errors import PipelineError

_PR_SET_PDEATHSIG = 1
# meshcat's server, with its web server bound to 127.0.0.1 (meshcat's own ``app.listen(port)``
# listens on every interface; only its ZeroMQ socket is on 127.0.0.1).
_SERVER = """
import functools
from meshcat.servers import zmqserver
_make_app = zmqserver.ZMQWebSocketBridge.make_app
def make_app(self):
    app = _make_app(self)
    app.listen = functools.partial(app.listen, address="127.0.0.1")
    return app
zmqserver.ZMQWebSocketBridge.make_app = make_app
zmqserver.main()
"""


class ViewerError(PipelineError):
    """The Meshcat server did not start."""


def _die_with_parent() -> None:  # pragma: no cover - runs in the child before exec
    try:
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        pass


class LiveViewer:
    """A Meshcat server on 127.0.0.1 and a visualizer connected to it.

    Attributes:
        vis: the ``meshcat.Visualizer`` to draw on.
        url: the page to open (``http://127.0.0.1:PORT/static/``).
        zmq_url: the server's command socket.
        pid: the server's process id.

    Use as a context manager; :meth:`close` stops the server and frees its ports.
    """

    def __init__(self, startup_timeout: float = 20.0) -> None:
        args = [sys.executable, "-u", "-c", _SERVER]
        self._proc = subprocess.Popen(args, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                      stderr=subprocess.DEVNULL, start_new_session=True,
                                      preexec_fn=_die_with_parent if sys.platform.startswith("linux") else None)
        try:
            self.zmq_url, self.url = self._read_urls(startup_timeout)
            with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL itself
                self.vis = meshcat.Visualizer(zmq_url=self.zmq_url)
        except BaseException:
            self.close()
            raise
        self.pid = self._proc.pid

    def _read_urls(self, timeout: float) -> tuple[str, str]:
        lines: list[str] = []

        def read() -> None:
            assert self._proc.stdout is not None
            for raw in self._proc.stdout:
                lines.append(raw.decode("utf-8", "replace").strip())
                if lines[-1].startswith("web_url="):
                    return

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        reader.join(timeout)
        zmq = next((x.split("=", 1)[1] for x in lines if x.startswith("zmq_url=")), None)
        web = next((x.split("=", 1)[1] for x in lines if x.startswith("web_url=")), None)
        if zmq is None or web is None:
            status = self._proc.poll()
            raise ViewerError("the Meshcat server did not start "
                              + (f"(it exited with status {status})" if status is not None
                                 else f"within {timeout:.0f} s") + "; try again, or use --html")
        return zmq, web

    def close(self) -> None:
        """Stop the server (SIGTERM, then SIGKILL after 5 s) and wait for it; idempotent."""
        proc = self._proc
        if proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(5.0)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        if proc.stdout is not None:
            proc.stdout.close()

    def __enter__(self) -> LiveViewer:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()


@contextlib.contextmanager
def signals_as_interrupt(signals: tuple[int, ...] = (signal.SIGTERM, signal.SIGHUP)) -> Iterator[list[str]]:
    """Within the block, ``signals`` raise KeyboardInterrupt as Ctrl-C does (so ``finally`` and
    ``with`` clean-ups run); yields the list of the names of the signals received.

    The previous handlers are restored on leaving. Main thread only (Python's rule).
    """
    received: list[str] = []

    def handler(signum: int, frame: FrameType | None) -> None:
        received.append(signal.Signals(signum).name)
        raise KeyboardInterrupt

    previous = {s: signal.signal(s, handler) for s in signals}
    try:
        yield received
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


def wait_forever() -> None:
    """Sleep until a signal raises (Ctrl-C, or a signal under :func:`signals_as_interrupt`)."""
    while True:
        time.sleep(3600)
