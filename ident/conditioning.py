"""Signal conditioning: from a joint log to samples the dynamics hold on exactly.

Three choices matter, each is a field of :class:`Conditioning` and each has a test that
shows its effect (``tests/test_conditioning.py``):

1. **The zero-order hold.** A sampled controller holds ``u_k`` over ``[t_k, t_{k+1})``.
   Integrating eq. 15 over that interval and dividing by ``Ts`` gives an *exact* relation::

       avg[Mt(q) ddq + b(q, dq)] + K (q_{k+1} - q_k)/Ts + F avg[sgn dq] = D u_k

   in which the acceleration enters only as ``(dq_{k+1} - dq_k)/Ts``. So each equation is
   placed at the interval's midpoint: ``ddq = (dq_{k+1} - dq_k)/Ts``, ``dq = (q_{k+1} -
   q_k)/Ts``, ``q = (q_k + q_{k+1})/2`` (second order in ``Ts`` for the nonlinear terms,
   exact for the linear ones). Pairing ``u_k`` with the state *at* ``t_k`` instead puts the
   equation half a sample early: at 16 ms and the arm's large damping, that bias alone
   inflates the identified inertias (``hold="sample"`` reproduces it, for comparison).
2. **Zero-phase filtering and differentiation.** Angles are smoothed with a forward-backward
   Butterworth filter (no lag) and differentiated through a cubic spline of the smoothed
   signal; a logged velocity column is used instead when present (``velocity="auto"``).
3. **Stiction.** At rest, Coulomb friction is anywhere in ``[-F, F]``, not ``F sgn(0)``.
   An equation of joint ``i`` is kept only where ``|dq_i|`` exceeds ``min_speed`` at both
   ends of its interval with the same sign, so ``avg sgn(dq_i) = +-1`` holds.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.interpolate import make_interp_spline
from scipy.signal import butter, sosfiltfilt

from errors import ConfigError
from ident.log import JointLog


@dataclass(frozen=True)
class Conditioning:
    """How a log is turned into equations.

    Attributes:
        cutoff_hz: low-pass cutoff for the angles (Hz); ``None`` chooses it from the
            log's noise (:func:`auto_cutoff`); ``0`` disables filtering.
        velocity: ``"auto"`` (use the log's ``dq`` if present), ``"log"`` (require it),
            ``"differentiate"`` (always from the angles).
        hold: ``"zoh"`` (equations at interval midpoints, see module doc) or ``"sample"``
            (the naive pairing of ``u_k`` with the state at ``t_k``; for comparison only).
        min_speed: rad/s; equations of a joint slower than this are left out (stiction).
        trim: s cut at both ends (filter edge effects).
    """

    cutoff_hz: float | None = None
    velocity: str = "auto"
    hold: str = "zoh"
    min_speed: float = 0.02
    trim: float = 0.2

    def __post_init__(self) -> None:
        if self.velocity not in ("auto", "log", "differentiate"):
            raise ConfigError(f"velocity must be 'auto', 'log' or 'differentiate', got {self.velocity!r}")
        if self.hold not in ("zoh", "sample"):
            raise ConfigError(f"hold must be 'zoh' or 'sample', got {self.hold!r}")

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


@dataclass(frozen=True)
class Equations:
    """Samples on which the dynamics are written, one row per interval.

    Attributes:
        t: (M,) s, where each equation holds (interval midpoints for ``hold="zoh"``).
        q, dq, ddq: (M, n) rad, rad/s, rad/s^2.
        u: (M, n) input (N m or V) held over the interval.
        mask: (M, n) bool, equation ``(k, i)`` is used (stiction filter).
        source: the log's name, for messages.
        cutoff_hz: the filter cutoff used (0: none).
        velocity_source: ``"log"`` or ``"differentiated"``.
        u_lowpass: (M, n) the input through the same zero-phase filter as the angles: what
            a model of the filtered motion can predict (validation compares against it;
            the fit uses ``u``, which is exact over each interval).
    """

    t: np.ndarray
    q: np.ndarray
    dq: np.ndarray
    ddq: np.ndarray
    u: np.ndarray
    mask: np.ndarray
    source: str
    cutoff_hz: float
    velocity_source: str
    u_lowpass: np.ndarray | None = None

    @property
    def n_equations(self) -> int:
        return int(self.mask.sum())


def auto_cutoff(q: np.ndarray, fs: float) -> float:
    """A cutoff (Hz) that keeps the motion and drops the sensor noise.

    The noise floor is the median power spectral density of the angles above ``fs/4``
    (white quantisation and sensor noise); the motion is what stands 100 times above it.
    The cutoff is twice the highest such frequency over the joints, within
    ``[0.5 Hz, min(20 Hz, fs/6)]``: clean logs are barely filtered, noisy ones hard.
    """
    from scipy.signal import welch

    f, P = welch(q - q.mean(axis=0), fs=fs, axis=0, nperseg=min(4096, max(16, q.shape[0] // 4)))
    floor = np.median(P[f > fs / 4], axis=0)
    last = [f[np.nonzero(P[:, j] > 100 * floor[j])[0].max()] if np.any(P[:, j] > 100 * floor[j]) else fs
            for j in range(q.shape[1])]
    return float(np.clip(2.0 * max(last), 0.5, min(20.0, fs / 6.0)))


def _lowpass(x: np.ndarray, fs: float, cutoff: float) -> np.ndarray:
    if cutoff <= 0 or cutoff >= 0.45 * fs:
        return x.copy()
    sos = butter(4, cutoff, fs=fs, output="sos")
    return sosfiltfilt(sos, x, axis=0)


def sample_period(log: JointLog, source: str) -> float:
    """The log's sample period (s); logs must be (nearly) uniformly sampled."""
    dt = np.diff(log.t)
    Ts = float(np.median(dt))
    if np.max(np.abs(dt - Ts)) > 0.05 * Ts:
        worst = int(np.argmax(np.abs(dt - Ts)))
        raise ConfigError(f"{source}: sampling is uneven (step {dt[worst]:.6g} s at row {worst + 2} against a "
                          f"median of {Ts:.6g} s); resample the log to a uniform rate first")
    return Ts


def condition(log: JointLog, options: Conditioning = Conditioning(), source: str = "log") -> Equations:
    """Turn a log into interval equations (see the module docstring).

    Raises:
        ConfigError: no input column, too short for the filter, ``velocity="log"`` without
            a velocity column, uneven sampling.
    """
    if log.input is None:
        raise ConfigError(f"{source}: the log has no input column (tau1.. or v1..); identification needs it")
    Ts = sample_period(log, source)
    fs = 1.0 / Ts
    cutoff = auto_cutoff(log.q, fs) if options.cutoff_hz is None else float(options.cutoff_hz)
    n_trim = int(round(options.trim / Ts))
    if log.n_samples < 2 * n_trim + 20:
        raise ConfigError(f"{source}: {log.n_samples} samples are too few to identify from (need at least "
                          f"{2 * n_trim + 20} at {fs:g} Hz)")
    use_log_dq = log.dq is not None and options.velocity in ("auto", "log")
    if options.velocity == "log" and log.dq is None:
        raise ConfigError(f"{source}: velocity='log' but the log has no dq columns")
    t = log.t - log.t[0]
    q = _lowpass(log.q, fs, cutoff)
    if use_log_dq:
        dq_s = _lowpass(log.dq, fs, cutoff)
        velocity_source = "log"
    else:
        spline = make_interp_spline(t, q, k=3)
        dq_s = spline.derivative(1)(t)
        velocity_source = "differentiated"
    u = log.input
    u_low = _lowpass(np.asarray(u, float), fs, cutoff)
    if options.hold == "zoh":
        sl = slice(n_trim, log.n_samples - 1 - n_trim)
        q_e = 0.5 * (q[sl] + q[sl.start + 1:sl.stop + 1])
        dq_e = 0.5 * (dq_s[sl] + dq_s[sl.start + 1:sl.stop + 1])
        if not use_log_dq:
            # average velocity over the interval: exact from the (smoothed) angles
            dq_e = (q[sl.start + 1:sl.stop + 1] - q[sl]) / Ts
        ddq_e = (dq_s[sl.start + 1:sl.stop + 1] - dq_s[sl]) / Ts
        ends = (dq_s[sl], dq_s[sl.start + 1:sl.stop + 1])
        t_e = log.t[sl] + 0.5 * Ts
        u_e = u[sl]
        # the held input's smooth version belongs to the interval's midpoint too
        u_low_e = 0.5 * (u_low[sl] + u_low[sl.start + 1:sl.stop + 1])
    else:
        sl = slice(n_trim, log.n_samples - n_trim)
        q_e, dq_e = q[sl], dq_s[sl]
        ddq_e = np.gradient(dq_s, Ts, axis=0)[sl]
        ends = (dq_e, dq_e)
        t_e, u_e, u_low_e = log.t[sl], u[sl], u_low[sl]
    lo, hi = ends
    mask = (np.abs(lo) > options.min_speed) & (np.abs(hi) > options.min_speed) & (np.sign(lo) == np.sign(hi))
    return Equations(t_e, q_e, dq_e, ddq_e, np.asarray(u_e, float), mask, source, cutoff, velocity_source, u_low_e)


#: samples per piece of a long log (:class:`ChunkedEquations`); logs up to this are conditioned whole
CHUNK_SAMPLES = 1_000_000


@dataclass(frozen=True)
class ChunkedEquations:
    """A long log's equations, conditioned piece by piece each time they are iterated.

    Memory is ``O(chunk)`` beyond the log itself: each piece is filtered with ``margin``
    samples of the log on either side (the zero-phase filter's and the spline's edge
    effects die out there) and only its own equations are kept, so the pieces join into
    :func:`condition` of the whole log (to the filter's transient, 1e-9 relative; a test
    compares them). The fits take these wherever they take :class:`Equations`.

    Attributes:
        log: the log (held, not copied).
        options: the conditioning, with ``cutoff_hz`` fixed (chosen once, on the start).
        source: the log's name, for messages.
        chunk: equations per piece.
        cutoff_hz: the filter cutoff used.
        velocity_source: ``"log"`` or ``"differentiated"``.
    """

    log: JointLog
    options: Conditioning
    source: str
    chunk: int
    cutoff_hz: float
    velocity_source: str

    @property
    def margin(self) -> int:
        fs = 1.0 / sample_period(self.log, self.source)
        settle = 20.0 * fs / self.cutoff_hz if self.cutoff_hz > 0 else 0.0  # 4th-order Butterworth: e^-50 in 20 periods
        return int(np.ceil(max(settle, 50.0)))

    def __iter__(self):
        log, N = self.log, self.log.n_samples
        Ts = sample_period(log, self.source)
        n_trim = int(round(self.options.trim / Ts))
        first, end = n_trim, (N - 1 - n_trim if self.options.hold == "zoh" else N - n_trim)
        piece = replace(self.options, trim=0.0)
        pad = self.margin
        for a in range(first, end, self.chunk):
            b = min(a + self.chunk, end)
            s0, s1 = max(a - pad, 0), min(b + pad + 1, N)
            sub = JointLog(log.t[s0:s1], log.q[s0:s1], log.joint_names,
                           None if log.input is None else log.input[s0:s1], log.input_kind,
                           None if log.dq is None else log.dq[s0:s1], metadata=log.metadata)
            eq = condition(sub, piece, self.source)
            keep = slice(a - s0, b - s0)  # with trim 0, equation j of the piece is interval s0 + j
            yield Equations(eq.t[keep], eq.q[keep], eq.dq[keep], eq.ddq[keep], eq.u[keep], eq.mask[keep],
                            self.source, self.cutoff_hz, self.velocity_source,
                            None if eq.u_lowpass is None else eq.u_lowpass[keep])

    @property
    def n_equations(self) -> int:
        """Equations used (one pass over the log)."""
        return sum(eq.n_equations for eq in self)

    def first(self) -> Equations:
        """The first piece (validation on training data of a long log scores this part)."""
        return next(iter(self))


def condition_long(log: JointLog, options: Conditioning = Conditioning(), source: str = "log",
                   chunk: int = CHUNK_SAMPLES) -> "Equations | ChunkedEquations":
    """:func:`condition` for a log of any length: whole up to ``chunk`` samples, else lazily
    in pieces (:class:`ChunkedEquations`), so a 10-million-sample log is fitted without
    copies of itself."""
    if log.n_samples <= chunk:
        return condition(log, options, source)
    if log.input is None:
        raise ConfigError(f"{source}: the log has no input column (tau1.. or v1..); identification needs it")
    Ts = sample_period(log, source)
    head = log.q[: min(log.n_samples, 1 << 20)]  # the noise floor needs no more than a million samples
    cutoff = auto_cutoff(head, 1.0 / Ts) if options.cutoff_hz is None else float(options.cutoff_hz)
    if options.velocity == "log" and log.dq is None:
        raise ConfigError(f"{source}: velocity='log' but the log has no dq columns")
    velocity = "log" if log.dq is not None and options.velocity in ("auto", "log") else "differentiated"
    return ChunkedEquations(log, replace(options, cutoff_hz=cutoff), source, int(chunk), cutoff, velocity)


def pieces(equations: "Equations | ChunkedEquations"):
    """The :class:`Equations` a fit iterates over: the thing itself, or a long log's pieces."""
    return iter(equations) if isinstance(equations, ChunkedEquations) else iter((equations,))
