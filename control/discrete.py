"""The loop as it runs: sampled every ``Ts``, zero-order hold, velocity differenced, optional delay.

At sample ``k`` the computer reads ``th_k`` (true angle plus noise ``n_k``), eq. 22
linearised in joint space gives ``u_k = U K (th_k - th_ref,k) + uff_k`` (``uff = K thdot_d``,
the ``Q`` term), the inner loop computes ``v_k`` and the amplifier holds it over
``[t_k, t_k+1)`` -- or over ``[t_k+1, t_k+2)`` with a one-sample computation delay. The
plant is exactly discretised (zero-order hold) at each member of the family, so every
closed-loop statement here is exact for the linearised family; nothing is approximated by
a continuous-time equivalent.

Inner loops (``variant``), all per joint, with ``w_k = (th_k - th_k-1) / Ts``:

* ``paper`` -- eq. 23 as PAPER_NOTES section 5 fixes it:
  ``e_k = u_k - K w_k``, ``I_k = I_k-1 + Ts e_k``, ``v_k = e_k + T I_k``.
* ``exact`` -- ``v = u + T int(u - K thd)``: ``I_k`` as above, ``v_k = u_k + T I_k``.
* ``dob`` -- a disturbance observer with ``Q = T/(s + T)`` discretised exactly (ZOH pole
  ``a = exp(-T Ts)``): ``dhat_k = a dhat_k-1 + (1 - a)(K w_k - v_applied)``, ``v_k = u_k - dhat_k``,
  where ``v_applied`` is the input that was held over ``[t_k-1, t_k)`` (``v_k-1``, or
  ``v_k-2`` with the delay): the observer compares like with like.
* ``none`` -- ``v_k = u_k`` (the paper's "without MFCS").

Closed-loop state ``z = [x_plant (2n), x_ctrl (m), x_delay (n if delayed)]`` with exogenous
inputs ``[n, th_ref, uff, w_d]`` (noise rad, reference rad, feed-forward V, plant-input
disturbance V) and outputs the true angle and the computed ``v``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg as sla

from control.uncertainty import PlantFamily, PlantMember
from errors import ConfigError

VARIANTS = ("paper", "exact", "dob", "none")


def zoh(member: PlantMember, Ts: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation ``x+ = Phi x + Gam v`` of a member, state ``[q, dq]``.

    Returns:
        ``Phi`` (2n, 2n), ``Gam`` (2n, n) rad/V and rad/(V s).
    """
    A, B = member.state_space()
    nx, nu = B.shape
    E = np.zeros((nx + nu, nx + nu))
    E[:nx, :nx], E[:nx, nx:] = A * Ts, B * Ts
    X = sla.expm(E)
    return X[:nx, :nx], X[:nx, nx:]


@dataclass(frozen=True)
class DiscreteController:
    """A linear inner loop ``xc+ = Ac xc + Bq q + Bu u``, ``v = Cc xc + Dq q + Du u`` (per joint blocks).

    Attributes:
        variant: one of :data:`VARIANTS`.
        K: (n,) V s/rad; T: (n,) 1/s; Ts: s; delay_samples: 0 or 1.
        Ac, Bq, Bu, Cc, Dq, Du: the matrices (m = states: see :meth:`state_names`).
    """

    variant: str
    K: np.ndarray
    T: np.ndarray
    Ts: float
    delay_samples: int
    Ac: np.ndarray
    Bq: np.ndarray
    Bu: np.ndarray
    Cc: np.ndarray
    Dq: np.ndarray
    Du: np.ndarray

    @property
    def n(self) -> int:
        return int(self.K.size)

    @property
    def m(self) -> int:
        return int(self.Ac.shape[0])

    def state_names(self) -> list[str]:
        """Per-joint state blocks, in order (each block has n entries)."""
        return {"paper": ["q_prev", "I"], "exact": ["q_prev", "I"], "none": [],
                "dob": ["q_prev", "dhat", "v_prev"] + (["v_prev2"] if self.delay_samples else [])}[self.variant]

    def reset_state(self, q0: np.ndarray) -> np.ndarray:
        """The state after ``reset(q0)``: ``q_prev = q0``, everything else 0 -> (m,)."""
        x = np.zeros(self.m)
        if self.m:
            x[:self.n] = q0
        return x


def discrete_controller(variant: str, K: np.ndarray, T: np.ndarray, Ts: float,
                        delay_samples: int = 0) -> DiscreteController:
    """Build the linear inner loop of ``variant`` (module docstring) for joints with ``K``, ``T``.

    Args:
        variant: ``paper``, ``exact``, ``dob`` or ``none``.
        K: (n,) V s/rad, the nominal model (eq. 20).
        T: (n,) 1/s, the filter of eq. 21.
        Ts: s, sampling period.
        delay_samples: 0 or 1 (the ``dob`` observer aligns its input with it).
    """
    if variant not in VARIANTS:
        raise ConfigError(f"unknown inner-loop variant {variant!r}; choose one of {list(VARIANTS)}")
    K = np.asarray(K, float)
    T = np.broadcast_to(np.asarray(T, float), K.shape).copy()
    n = K.size
    I, Z = np.eye(n), np.zeros((n, n))
    Kd, Td = np.diag(K), np.diag(T)
    if variant == "none":
        e0 = np.zeros((0, 0))
        return DiscreteController(variant, K, T, Ts, delay_samples, e0, np.zeros((0, n)), np.zeros((0, n)),
                                  np.zeros((n, 0)), Z.copy(), I.copy())
    if variant in ("paper", "exact"):
        # states [q_prev, I]; e = u - K (q - q_prev)/Ts; I+ = I + Ts e
        Ac = np.block([[Z, Z], [Kd, I]])
        Bq = np.vstack([I, -Kd])
        Bu = np.vstack([Z, Ts * I])
        if variant == "paper":   # v = e + T I+ = (1 + T Ts) e + T I
            G = I + Ts * Td
            Cc = np.hstack([G @ Kd / Ts, Td])
            Dq, Du = -G @ Kd / Ts, G
        else:                    # v = u + T I+
            Cc = np.hstack([Td @ Kd, Td])
            Dq, Du = -Td @ Kd, I + Ts * Td
        return DiscreteController(variant, K, T, Ts, delay_samples, Ac, Bq, Bu, Cc, Dq, Du)
    # dob: states [q_prev, dhat, v1 (, v2)]
    a = np.diag(np.exp(-T * Ts))
    b = I - a
    blocks = 4 if delay_samples else 3
    m = blocks * n
    # dhat+ = a dhat + b (K (q - q_prev)/Ts - v_app); v = u - dhat+
    v_app = 2 if delay_samples == 0 else 3
    row_dhat = np.zeros((n, m))
    row_dhat[:, n:2 * n] = a
    row_dhat[:, 0:n] = -b @ Kd / Ts
    row_dhat[:, v_app * n:(v_app + 1) * n] = -b
    dq_dhat = b @ Kd / Ts
    Cc = -row_dhat
    Dq, Du = -dq_dhat, I.copy()
    Ac = np.zeros((m, m))
    Bq = np.zeros((m, n))
    Bu = np.zeros((m, n))
    Bq[0:n] = I                                   # q_prev+ = q
    Ac[n:2 * n], Bq[n:2 * n] = row_dhat, dq_dhat  # dhat+
    Ac[2 * n:3 * n], Bq[2 * n:3 * n], Bu[2 * n:3 * n] = Cc, Dq, Du  # v1+ = v
    if delay_samples:
        Ac[3 * n:4 * n, 2 * n:3 * n] = I          # v2+ = v1
    return DiscreteController(variant, K, T, Ts, delay_samples, Ac, Bq, Bu, Cc, Dq, Du)


@dataclass(frozen=True)
class SampledFamily:
    """The family discretised once (independent of ``T``): reused by every candidate design.

    Attributes:
        Ts: s; delay_samples: 0 or 1.
        Phi: (N, 2n, 2n); Gam: (N, 2n, n): ZOH of each member.
        omega: (F,) rad/s, the frequency grid (0, pi/Ts].
        P: (N, F, n, n) rad/V, the pulse transfer ``th(z)/v(z)`` on the grid.
        members: the family's members, same order.
    """

    Ts: float
    delay_samples: int
    Phi: np.ndarray
    Gam: np.ndarray
    omega: np.ndarray
    P: np.ndarray
    members: tuple[PlantMember, ...]

    @property
    def n(self) -> int:
        return int(self.Gam.shape[-1])

    @property
    def z(self) -> np.ndarray:
        return np.exp(1j * self.omega * self.Ts)


def frequency_grid_discrete(Ts: float, points: int = 300, lowest: float = 0.1) -> np.ndarray:
    """Log-spaced grid from ``lowest`` rad/s to the Nyquist frequency ``pi/Ts`` (included).

    The default starts a decade below the outer loop's ``|U| = 0.8`` rad/s, where the
    sampled ``|S|`` is already below -50 dB, and spaces the points 2.7 % apart.
    """
    return np.logspace(np.log10(lowest), np.log10(np.pi / Ts), points)


def sample_family(family: PlantFamily, Ts: float, delay_samples: int = 0,
                  omega: np.ndarray | None = None) -> SampledFamily:
    """Discretise every member and evaluate its pulse transfer on the grid."""
    if not Ts > 0:
        raise ConfigError(f"sampling period Ts = {Ts} s must be > 0")
    if delay_samples not in (0, 1):
        raise ConfigError(f"delay_samples must be 0 or 1, got {delay_samples}")
    omega = frequency_grid_discrete(Ts) if omega is None else np.asarray(omega, float)
    pairs = [zoh(m, Ts) for m in family.members]
    Phi = np.stack([p for p, _ in pairs])
    Gam = np.stack([g for _, g in pairs])
    n = family.n
    z = np.exp(1j * omega * Ts)
    eye = np.eye(2 * n)
    # P(z) = [I 0] (z I - Phi)^-1 Gam, batched over members and frequencies
    Rz = z[None, :, None, None] * eye - Phi[:, None]
    X = np.linalg.solve(Rz, np.broadcast_to(Gam[:, None], Rz.shape[:2] + Gam.shape[1:]))
    return SampledFamily(Ts, delay_samples, Phi, Gam, omega, X[:, :, :n, :], family.members)


@dataclass(frozen=True)
class ClosedLoopSS:
    """Batched sampled closed loops ``z+ = A z + B w``, ``y = C z + D w``.

    Attributes:
        A: (N, nz, nz). B: (N, nz, 4n) for ``w = [n, th_ref, uff, w_d]``.
        C_q: (nz,) -> (n, nz) true angle; C_v, D_v: computed input ``v = C_v z + D_v w``.
    """

    A: np.ndarray
    B: np.ndarray
    C_q: np.ndarray
    C_v: np.ndarray
    D_v: np.ndarray

    def spectral_radius(self) -> np.ndarray:
        """(N,) ``max |eig(A)|`` per member: the loop is stable iff < 1."""
        return np.abs(np.linalg.eigvals(self.A)).max(axis=-1)


def closed_loop(sf: SampledFamily, ctrl: DiscreteController, U: float) -> ClosedLoopSS:
    """Assemble the sampled closed loop of every member (module docstring)."""
    n, m, d = sf.n, ctrl.m, sf.delay_samples
    N = sf.Phi.shape[0]
    nx = 2 * n
    nz = nx + m + d * n
    Cp = np.hstack([np.eye(n), np.zeros((n, n))])
    UK = U * np.diag(ctrl.K)
    Gq = ctrl.Dq + ctrl.Du @ UK          # v = Cc xc + Gq q_m + Du (-UK q_ref + uff)
    Bq = ctrl.Bq + ctrl.Bu @ UK
    # exogenous w = [n, q_ref, uff, w_d]
    Wv = np.hstack([Gq, -ctrl.Du @ UK, ctrl.Du, np.zeros((n, n))])    # v's direct terms
    Wc = np.hstack([Bq, -ctrl.Bu @ UK, ctrl.Bu, np.zeros((m, n))])    # xc+'s terms
    Cv = np.zeros((n, nz))
    Cv[:, :nx] = Gq @ Cp
    Cv[:, nx:nx + m] = ctrl.Cc
    A = np.zeros((N, nz, nz))
    B = np.zeros((N, nz, 4 * n))
    Ew = np.zeros((n, 4 * n))
    Ew[:, 3 * n:] = np.eye(n)
    if d == 0:
        A[:, :nx, :] = sf.Gam @ Cv
        A[:, :nx, :nx] += sf.Phi
        B[:, :nx] = sf.Gam @ (Wv + Ew)
    else:
        A[:, :nx, :nx] = sf.Phi
        A[:, :nx, nx + m:] = sf.Gam
        B[:, :nx] = sf.Gam @ Ew
        A[:, nx + m:, :] = Cv
        B[:, nx + m:] = Wv
    A[:, nx:nx + m, :nx] = Bq @ Cp
    A[:, nx:nx + m, nx:nx + m] = ctrl.Ac
    B[:, nx:nx + m] = Wc
    C_q = np.zeros((n, nz))
    C_q[:, :n] = np.eye(n)
    return ClosedLoopSS(A, B, C_q, Cv, Wv)


def controller_response(ctrl: DiscreteController, U: float, z: np.ndarray) -> np.ndarray:
    """``Cv(z)``: measured angle -> computed input with eq. 22 linearised, (F, n, n) V/rad."""
    n, m = ctrl.n, ctrl.m
    UK = U * np.diag(ctrl.K)
    Gq = ctrl.Dq + ctrl.Du @ UK
    if m == 0:
        return np.broadcast_to(Gq, (z.size, n, n)).astype(complex)
    Bq = ctrl.Bq + ctrl.Bu @ UK
    R = z[:, None, None] * np.eye(m) - ctrl.Ac
    return ctrl.Cc @ np.linalg.solve(R, np.broadcast_to(Bq, (z.size, m, n))) + Gq


def controller_response_diagonal(ctrl: DiscreteController, U: float, z: np.ndarray) -> np.ndarray:
    """The diagonal of :func:`controller_response` (every variant is per joint): (F, n) V/rad.

    Each joint's controller is a 1-joint copy, so this costs ``n`` scalar evaluations.
    """
    out = np.empty((z.size, ctrl.n), complex)
    for i in range(ctrl.n):
        one = discrete_controller(ctrl.variant, ctrl.K[i:i + 1], ctrl.T[i:i + 1], ctrl.Ts, ctrl.delay_samples)
        out[:, i] = controller_response(one, U, z)[:, 0, 0]
    return out


def loop_at_input(sf: SampledFamily, ctrl: DiscreteController, U: float) -> np.ndarray:
    """``L(z) = -z^-d Cv(z) P(z)``, the loop broken at the plant input: (N, F, n, n)."""
    z = sf.z
    c = controller_response_diagonal(ctrl, U, z) * (z ** (-sf.delay_samples))[:, None]
    return -c[None, :, :, None] * sf.P


def inv_small(A: np.ndarray) -> np.ndarray:
    """Batched inverse of (..., n, n); closed form (adjugate) for n = 3, LAPACK otherwise."""
    if A.shape[-1] != 3:
        return np.linalg.inv(A)
    a, b, c = A[..., 0, 0], A[..., 0, 1], A[..., 0, 2]
    d, e, f = A[..., 1, 0], A[..., 1, 1], A[..., 1, 2]
    g, h, i = A[..., 2, 0], A[..., 2, 1], A[..., 2, 2]
    out = np.empty_like(A)
    out[..., 0, 0] = e * i - f * h
    out[..., 0, 1] = c * h - b * i
    out[..., 0, 2] = b * f - c * e
    out[..., 1, 0] = f * g - d * i
    out[..., 1, 1] = a * i - c * g
    out[..., 1, 2] = c * d - a * f
    out[..., 2, 0] = d * h - e * g
    out[..., 2, 1] = b * g - a * h
    out[..., 2, 2] = a * e - b * d
    det = a * out[..., 0, 0] + b * out[..., 1, 0] + c * out[..., 2, 0]
    out /= det[..., None, None]
    return out


def max_singular_value(S: np.ndarray, absS: np.ndarray | None = None) -> tuple[float, tuple[int, ...]]:
    """``max sigma_max(S)`` over all leading indices of (..., n, n), and where.

    Exact, but the SVD runs only where an upper bound, ``min(||S||_F, sqrt(||S||_1 ||S||_inf))``,
    exceeds the largest ``|S_ii|`` (a lower bound): a small part of a frequency grid when
    the loops are nearly decoupled.
    """
    absS = np.abs(S) if absS is None else absS
    lower = float(np.diagonal(absS, axis1=-2, axis2=-1).max())
    fro = np.sqrt((absS ** 2).sum(axis=(-1, -2)))
    holder = np.sqrt(absS.sum(axis=-1).max(axis=-1) * absS.sum(axis=-2).max(axis=-1))
    cand = np.argwhere(np.minimum(fro, holder) > lower)
    if cand.size == 0:
        where = np.unravel_index(int(np.argmax(np.abs(np.diagonal(S, axis1=-2, axis2=-1)).max(axis=-1))),
                                 S.shape[:-2])
        return lower, tuple(int(x) for x in where)
    sv = np.linalg.svd(S[tuple(cand.T)], compute_uv=False)[:, 0]
    k = int(np.argmax(sv))
    if sv[k] < lower:
        where = np.unravel_index(int(np.argmax(np.abs(np.diagonal(S, axis1=-2, axis2=-1)).max(axis=-1))),
                                 S.shape[:-2])
        return lower, tuple(int(x) for x in where)
    return float(sv[k]), tuple(int(x) for x in cand[k])


def lyapunov_batched(A: np.ndarray, Q: np.ndarray, tol: float = 1e-12, max_iter: int = 60) -> np.ndarray:
    """``X = sum_k A^k Q A^k'`` (``X = A X A' + Q``) for stable (N, m, m) ``A`` by doubling."""
    X = Q.copy()
    Ak = A.copy()
    for _ in range(max_iter):
        dX = Ak @ X @ np.swapaxes(Ak, -1, -2)
        X = X + dX
        Ak = Ak @ Ak
        if np.max(np.abs(dX)) <= tol * max(1.0, np.max(np.abs(X))):
            break
    return X


def noise_gains(cl: ClosedLoopSS, n: int) -> tuple[np.ndarray, np.ndarray]:
    """RMS response to unit white noise on every measured angle (the sampled ``Gn``).

    Returns:
        ``(q_gain, v_gain)``: (N, n) rad rms per rad rms (``||Gn||_2`` per joint) and
        V rms per rad rms of sensor noise.
    """
    Bn = cl.B[:, :, :n]
    X = lyapunov_batched(cl.A, Bn @ np.swapaxes(Bn, -1, -2))
    q_var = np.einsum("ij,njk,ik->ni", cl.C_q, X, cl.C_q)
    Dn = cl.D_v[:, :n]
    v_var = np.einsum("ij,njk,ik->ni", cl.C_v, X, cl.C_v) + np.sum(Dn**2, axis=1)[None]
    return np.sqrt(np.maximum(q_var, 0.0)), np.sqrt(np.maximum(v_var, 0.0))


def simulate_linear(cl: ClosedLoopSS, z0: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Run the batched linear loop.

    Args:
        cl: closed loops (N members).
        z0: (N, nz) initial states.
        w: (K, N, 4n) exogenous inputs per sample.

    Returns:
        ``(q, v)``: (K, N, n) true angles and computed inputs at each sample.
    """
    K = w.shape[0]
    N, nz = z0.shape
    wt = np.ascontiguousarray(np.swapaxes(w, 0, 1))                  # (N, K, 4n)
    Bw = np.swapaxes(wt @ np.swapaxes(cl.B, -1, -2), 0, 1)            # (K, N, nz)
    Z = np.empty((K, N, nz))
    z = z0.copy()[..., None]
    A = cl.A
    for k in range(K):
        Z[k] = z[..., 0]
        z = A @ z
        z[..., 0] += Bw[k]
    q = Z @ cl.C_q.T
    v = Z @ cl.C_v.T + w @ cl.D_v.T
    return q, v


def initial_state(sf: SampledFamily, ctrl: DiscreteController, q0: np.ndarray) -> np.ndarray:
    """(N, nz): each member at rest at ``q0`` (member coordinates ``q0 - q_m``), controller reset there."""
    n = sf.n
    rows = []
    for mem in sf.members:
        dq0 = np.asarray(q0, float) - mem.q
        z = np.zeros(2 * n + ctrl.m + sf.delay_samples * n)
        z[:n] = dq0
        z[2 * n:2 * n + ctrl.m] = ctrl.reset_state(dq0)
        rows.append(z)
    return np.array(rows)
