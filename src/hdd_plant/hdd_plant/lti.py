"""Small linear time-invariant helpers over numpy arrays (no ROS).

Continuous models are built as :class:`StateSpace` objects from the
dissertation's transfer functions, connected in series / parallel, and
discretized exactly with a zero-order hold, optionally with a fractional
input delay (the modified z-transform).  Frequency responses are evaluated
from the same matrices the simulation steps, so the loop analysis describes
exactly what runs.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm


@dataclass(frozen=True)
class StateSpace:
    """Continuous (``dt is None``) or discrete state-space model.

    ``x' = A x + B u``, ``y = C x + D u`` with 2-D arrays throughout.
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    dt: float | None = None

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    @property
    def n_inputs(self) -> int:
        return self.B.shape[1]

    @property
    def n_outputs(self) -> int:
        return self.C.shape[0]

    def freqresp(self, f_hz: np.ndarray) -> np.ndarray:
        """Complex frequency response, shape ``(len(f_hz), n_outputs, n_inputs)``.

        Continuous models are evaluated at ``s = j 2 pi f``, discrete ones at
        ``z = exp(j 2 pi f dt)``.
        """
        f_hz = np.atleast_1d(np.asarray(f_hz, dtype=float))
        if self.dt is None:
            points = 2j * np.pi * f_hz
        else:
            points = np.exp(2j * np.pi * f_hz * self.dt)
        eye = np.eye(self.n_states)
        out = np.empty((f_hz.size, self.n_outputs, self.n_inputs), dtype=complex)
        # (p I - A) x = B solved for a stack of points at once (one LAPACK solve each, no Python
        # per point), in slices that keep the stack of matrices to a few MB
        step = max(1, (4 << 20) // (16 * max(1, self.n_states) ** 2))
        for i in range(0, points.size, step):
            p = points[i:i + step, None, None]
            out[i:i + step] = self.C @ np.linalg.solve(p * eye - self.A, self.B) + self.D
        return out


def _as2d(m, rows: int | None = None, cols: int | None = None) -> np.ndarray:
    a = np.atleast_2d(np.asarray(m, dtype=float))
    if a.size == 0:
        a = np.zeros((rows or 0, cols or 0))
    return a


def ss(A, B, C, D, dt: float | None = None) -> StateSpace:
    """Build a :class:`StateSpace`, accepting scalars and 1-D rows."""
    A = _as2d(A)
    n = A.shape[0]
    B = _as2d(B).reshape(n, -1) if n else _as2d(B, 0, 1)
    C = _as2d(C).reshape(-1, n) if n else _as2d(C, 1, 0)
    D = _as2d(D).reshape(C.shape[0], B.shape[1])
    return StateSpace(A, B, C, D, dt)


def gain(k: float) -> StateSpace:
    """Static gain as a stateless model."""
    return StateSpace(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[float(k)]]))


def tf2ss(num, den) -> StateSpace:
    """Proper SISO transfer function (descending powers of s) to state space.

    Observable canonical form after normalizing the leading denominator
    coefficient; adequate for the low-order factors used here (order <= 2).
    """
    num = np.atleast_1d(np.asarray(num, dtype=float))
    den = np.atleast_1d(np.asarray(den, dtype=float))
    if num.size > den.size:
        raise ValueError("transfer function is improper")
    num = np.concatenate([np.zeros(den.size - num.size), num]) / den[0]
    den = den / den[0]
    n = den.size - 1
    d = num[0]
    if n == 0:
        return gain(d)
    # y^(n) + a1 y^(n-1) + ... = b0 u^(n) + ... ; strictly proper remainder
    b = num[1:] - d * den[1:]
    A = np.zeros((n, n))
    A[:, 0] = -den[1:]
    A[:-1, 1:] = np.eye(n - 1)
    return ss(A, b.reshape(n, 1), np.eye(1, n), [[d]])


def ss2tf_siso(A: np.ndarray, B: np.ndarray, C: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(num, den)`` of a single-input single-output state space, as ``scipy.signal.ss2tf`` gives
    them to the last bit (``num`` of shape ``(1, n + 1)``): ``den`` the characteristic polynomial
    of ``A``, ``num`` that of ``A - B C`` plus ``(D - 1) den``.

    The same floats without scipy's normalization of the arguments, which cost more than the
    polynomials for the observer's five states (a population designs one per drive)."""
    den = np.poly(A)
    num = np.empty((1, A.shape[0] + 1))
    num[0] = np.poly(A - np.dot(B, np.atleast_2d(C[0, :]))) + (D[0] - 1) * den
    return num, den


def second_order(k: float, m: float, b: float, kk: float) -> StateSpace:
    """``k / (m s^2 + b s + kk)`` as a mass-spring-damper, states (position, velocity).

    Physical coordinates keep the realization well conditioned.
    """
    A = [[0.0, 1.0], [-kk / m, -b / m]]
    return ss(A, [[0.0], [k / m]], [[1.0, 0.0]], [[0.0]])


def series(*systems: StateSpace) -> StateSpace:
    """Cascade ``systems[0] -> systems[1] -> ...`` (signal flows left to right)."""
    out = systems[0]
    for nxt in systems[1:]:
        # [[A1, 0], [B2 C1, A2]], placed by slices: np.block's checks cost more than the product
        n1 = out.n_states
        A = np.zeros((n1 + nxt.n_states, n1 + nxt.n_states))
        A[:n1, :n1] = out.A
        A[n1:, :n1] = nxt.B @ out.C
        A[n1:, n1:] = nxt.A
        B = np.vstack([out.B, nxt.B @ out.D])
        C = np.hstack([nxt.D @ out.C, nxt.C])
        D = nxt.D @ out.D
        out = StateSpace(A, B, C, D, out.dt)
    return out


def parallel(*systems: StateSpace) -> StateSpace:
    """Sum of SISO (or same-shape) systems driven by the same input."""
    A = _blockdiag([s.A for s in systems])
    B = np.vstack([s.B for s in systems])
    C = np.hstack([s.C for s in systems])
    D = sum(s.D for s in systems)
    return StateSpace(A, B, C, D, systems[0].dt)


def _blockdiag(mats: list[np.ndarray]) -> np.ndarray:
    n = sum(m.shape[0] for m in mats)
    out = np.zeros((n, n))
    i = 0
    for m in mats:
        k = m.shape[0]
        out[i:i + k, i:i + k] = m
        i += k
    return out


def zoh_integrals(A: np.ndarray, B: np.ndarray, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(exp(A t), int_0^t exp(A s) ds B)`` from one augmented exponential."""
    n, m = B.shape
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = A * t
    aug[:n, n:] = B * t
    e = expm(aug)
    return e[:n, :n], e[:n, n:]


def zoh_with_delay(A: np.ndarray, B: np.ndarray, ts: float, delay: float):
    """Exact discretization of ``x' = A x + B u(t - delay)`` with ``u`` held.

    ``u[k]`` is applied from ``k ts + delay`` to ``(k+1) ts + delay``, with
    ``0 <= delay <= ts``.  Then (modified z-transform, e.g. Franklin, Powell &
    Workman, *Digital Control of Dynamic Systems*, Sec. 4.3.4)::

        x[k+1] = Phi x[k] + Gamma0 u[k] + Gamma1 u[k-1]

    Returns
    -------
    Phi, Gamma0, Gamma1 : ndarray
    """
    if not 0.0 <= delay <= ts:
        raise ValueError(f"fractional delay {delay} s must lie in [0, {ts}] s")
    if delay == 0.0:
        # the plain hold: Gamma0 is the exponential's own block and Gamma1 = 0, one exponential
        # where the general case takes three (the same floats: the other two are this one and I)
        phi, gamma0 = zoh_integrals(A, B, ts)
        return phi, gamma0, np.zeros_like(gamma0)
    phi, _ = zoh_integrals(A, B, ts)
    e_rest, gamma0 = zoh_integrals(A, B, ts - delay)
    _, g_delay = zoh_integrals(A, B, delay)
    gamma1 = e_rest @ g_delay
    return phi, gamma0, gamma1


def bilinear_first_order(zero_rad_s: float, ts: float) -> tuple[float, float]:
    """Tustin image of ``(s + a)``: coefficients ``(c0, c1)`` of ``c0 + c1 z^-1``.

    ``s -> (2/ts) (1 - z^-1)/(1 + z^-1)`` gives
    ``(s + a) -> [(2/ts + a) - (2/ts - a) z^-1] / (1 + z^-1)``; the
    ``(1 + z^-1)`` factors cancel between equal numbers of numerator and
    denominator factors.
    """
    k = 2.0 / ts
    return k + zero_rad_s, -(k - zero_rad_s)
