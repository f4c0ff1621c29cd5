"""Re-integration of a control history in Cartesian coordinates (the verification's integrator).

ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω, ω̇ = ψ(t), v̇ = a(t) from a start state, with the control clipped
to its limits and a rate limiter on ω and v.  Piece by piece (between control breaks), exactly:
each piece is cut where its control polynomial crosses a control limit (clip) and where the ω / v
limiter engages or releases (polynomial roots); in between, ω, θ and v are polynomials (the exact
integrals of the applied control) and x, y come from Gauss–Legendre quadrature of v cos θ,
v sin θ between consecutive output times, batched over all segments (≈1e-8 m against solve_ivp
at rtol 1e-13).  Should a piece need more than a few dozen limiter events, its rest is
integrated by ``scipy.integrate.solve_ivp`` (DOP853, rtol 1e-10); ``method="solve_ivp"``
integrates every piece so (the reference the exact path is tested against).
"""

from __future__ import annotations

import bisect
from collections.abc import Callable, Sequence
from math import cos, sin

import numpy as np

from gcs_planner.trajectory.limits import Scenario, VehicleLimits


def solve_ivp(*args, **kwargs):  # noqa: ANN002, ANN003 - scipy's signature
    """``scipy.integrate.solve_ivp``, imported on first use (``scipy.integrate`` pulls in
    ``scipy.optimize``: a large share of a fresh ``plan --method seed`` process that needs
    neither)."""
    from scipy.integrate import solve_ivp as ivp

    return ivp(*args, **kwargs)


class ControlHistory:
    """Piecewise-polynomial control u(t) (physical units), clipped to [lower, upper].

    Parameters
    ----------
    breaks_s : ndarray (K+1,)
        Interval boundaries, absolute time, non-decreasing.
    coeffs : sequence of ndarray (nu, d+1)
        Per interval, power-basis coefficients (highest first) in σ = (t − b_k)/(b_{k+1} − b_k).
    """

    def __init__(self, breaks_s: np.ndarray, coeffs: Sequence[np.ndarray], lower: np.ndarray,
                 upper: np.ndarray) -> None:
        keep = [k for k in range(len(coeffs)) if breaks_s[k + 1] - breaks_s[k] > 1e-12]
        self.starts = [float(breaks_s[k]) for k in keep]
        self.widths = [float(breaks_s[k + 1] - breaks_s[k]) for k in keep]
        self.coeffs = [[list(map(float, row)) for row in np.asarray(coeffs[k])] for k in keep]
        self.lower = [float(v) for v in lower]
        self.upper = [float(v) for v in upper]
        self.t_end = float(breaks_s[-1])
        self._packed: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    @property
    def breaks(self) -> list[float]:
        return self.starts + [self.t_end]

    def __call__(self, t: float) -> list[float]:
        if not self.starts:
            return [0.0] * len(self.lower)
        k = min(max(bisect.bisect_right(self.starts, t) - 1, 0), len(self.starts) - 1)
        return self.eval_in(k, t)

    def evaluate(self, t_s: np.ndarray) -> np.ndarray:
        """u at the times ``t_s`` (vectorised ``__call__``): array (len(t_s), nu)."""
        t = np.atleast_1d(np.asarray(t_s, float))
        nu = len(self.lower)
        if not self.starts:
            return np.zeros((len(t), nu))
        if self._packed is None:  # (coefficients, starts, widths) as arrays, built once
            deg = max(len(row) for rows in self.coeffs for row in rows)
            c = np.zeros((len(self.starts), nu, deg))
            for k, rows in enumerate(self.coeffs):
                for i, row in enumerate(rows):
                    c[k, i, deg - len(row):] = row
            self._packed = (c, np.asarray(self.starts), np.asarray(self.widths))
        c, starts, widths = self._packed
        deg = c.shape[2]
        k = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.starts) - 1)
        sig = (t - starts[k]) / widths[k]
        acc = np.zeros((len(t), nu))
        for j in range(deg):
            acc = acc * sig[:, None] + c[k, :, j]
        return np.clip(acc, np.asarray(self.lower), np.asarray(self.upper))

    def window(self, t0_s: float, t1_s: float) -> ControlHistory:
        """The pieces that lie in [``t0_s``, ``t1_s``] (a phase's), as a history of their own."""
        eps = 1e-9 * max(1.0, abs(t1_s))
        keep = [k for k, (a, w) in enumerate(zip(self.starts, self.widths, strict=True))
                if a >= t0_s - eps and a + w <= t1_s + eps]
        return ControlHistory(np.array([self.starts[k] for k in keep] + [float(t1_s)]),
                              [self.coeffs[k] for k in keep], np.asarray(self.lower),
                              np.asarray(self.upper))

    def excess(self) -> tuple[float, float, list[float]]:
        """How far the *unclipped* polynomials leave their limits, over every whole piece
        (between the collocation points and beyond the last one, not only at them).

        Returns (peak, t_s, impulses): the largest excess over a limit relative to that limit
        (exact: end points and real critical points, :func:`poly_range`) and when it happens;
        and per control, the largest excess integrated over one piece, ∫ (|u| − limit)⁺ dt
        (exact, between the polynomial's crossings of the limit): by how much clipping the
        control to its limit changes the state it drives (ω for ψ, v for a) within a piece.
        """
        from gcs_planner.trajectory.polybatch import outside_integrals

        peak, t_peak = 0.0, self.starts[0] if self.starts else 0.0
        impulses = [0.0] * len(self.lower)
        outside: dict[tuple[int, int], tuple[list, list]] = {}  # (control, length): rows, widths
        for a, w, rows in zip(self.starts, self.widths, self.coeffs, strict=True):
            for i, (row, lo, hi) in enumerate(zip(rows, self.lower, self.upper, strict=True)):
                c = np.asarray(row, float)
                umin, umax = poly_range(c, lo, hi)
                if umin >= lo and umax <= hi:
                    continue
                rel = max(umax - hi, lo - umin) / max(abs(lo), abs(hi))
                if rel > peak:
                    sig = np.linspace(0.0, 1.0, 201)
                    peak, t_peak = rel, a + w * float(sig[np.argmax(np.abs(np.polyval(c, sig)))])
                grp = outside.setdefault((i, len(c)), ([], []))
                grp[0].append(c)
                grp[1].append(w)
        for (i, _), (cs, ws) in outside.items():  # outside_integral, batched per control and degree
            imp = np.asarray(ws) * outside_integrals(np.array(cs), self.lower[i], self.upper[i])
            impulses[i] = max(impulses[i], float(imp.max()))
        return peak, t_peak, impulses

    def eval_in(self, k: int, t: float) -> list[float]:
        """u(t) from interval ``k``'s polynomial (also at its right end, where u may jump)."""
        s = (t - self.starts[k]) / self.widths[k]
        out = []
        for row, lo, hi in zip(self.coeffs[k], self.lower, self.upper, strict=True):
            acc = 0.0
            for c in row:
                acc = acc * s + c
            out.append(lo if acc < lo else hi if acc > hi else acc)
        return out


def _limit(u: float, x: float, cap: float) -> float:
    """The vehicle's rate limiter: a rate that would push the state beyond ±cap is zeroed there."""
    if (x >= cap and u > 0.0) or (x <= -cap and u < 0.0):
        return 0.0
    return u


#: Gauss–Legendre rule used between consecutive output times of an exactly integrable piece.
_GL_X, _GL_W = np.polynomial.legendre.leggauss(8)


_RANGE_GRID = np.linspace(0.0, 1.0, 17)
_VANDER: dict[int, np.ndarray] = {}
_INT_DIV: dict[int, np.ndarray] = {}
_RAMP: dict[int, tuple[np.ndarray, np.ndarray]] = {}


def _horner(c: np.ndarray, x: float) -> float:
    """Polynomial ``c`` (highest first) at the scalar ``x`` (np.polyval without its overhead)."""
    acc = 0.0
    for ci in (c.tolist() if isinstance(c, np.ndarray) else c):
        acc = acc * x + ci
    return float(acc)


def _polyval(c: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``np.polyval(c, x)`` for a coefficient array and an array ``x`` (same arithmetic)."""
    y = np.zeros_like(x)
    for ci in c.tolist():
        y = y * x + ci
    return y


def poly_range(c: np.ndarray, lo: float = -np.inf, hi: float = np.inf) -> tuple[float, float]:
    """Min and max of the polynomial ``c`` (highest first) over σ ∈ [0, 1] — exact (end points and
    real critical points) unless a cheaper rigorous bound already shows it inside (lo, hi), in
    which case values inside (lo, hi) that enclose the range are returned (callers only compare
    them with lo, hi): first |p(σ) − p(0)| ≤ Σ|c_i| (i below the constant term), then a grid with
    a Lipschitz / curvature margin."""
    n = len(c)
    if n == 1:
        return float(c[0]), float(c[0])
    p0 = float(c[-1])
    ac = np.abs(c)
    spread = float(ac[:-1].sum())
    if p0 - spread > lo and p0 + spread < hi:
        return p0 - spread, p0 + spread
    vander = _VANDER.get(n)
    if vander is None:
        vander = _VANDER[n] = np.vander(_RANGE_GRID, n)
    vals = vander @ c
    vmin, vmax = float(vals.min()), float(vals.max())
    ramp = _RAMP.get(n)
    if ramp is None:
        k = np.arange(n - 1, 0, -1)
        ramp = _RAMP[n] = (k, k[:-1] * (k[:-1] - 1))
    h = _RANGE_GRID[1] - _RANGE_GRID[0]
    # between grid points p exceeds the larger end value by at most h/2·max|p'| and (chord error)
    # by at most h²/8·max|p''|: both bounds are rigorous, the smaller one is used
    lip = float(np.sum(ac[:-1] * ramp[0]))
    margin = 0.5 * lip * h
    if n > 2:
        margin = min(margin, 0.125 * h * h * float(np.sum(ac[:-2] * ramp[1])))
    if vmin - margin > lo and vmax + margin < hi:
        return vmin, vmax
    pts = [0.0, 1.0]
    if n > 2:
        r = np.roots(np.polyder(c))
        pts.extend(float(z.real) for z in r if abs(z.imag) < 1e-9 and 0.0 < z.real < 1.0)
    vals = np.polyval(c, np.asarray(pts))
    return float(vals.min()), float(vals.max())


def outside_integral(c: np.ndarray, lo: float, hi: float) -> float:
    """∫₀¹ of the part of polynomial ``c`` outside [lo, hi]: (p − hi)⁺ + (lo − p)⁺, exactly."""
    cuts = {0.0, 1.0}
    for bound in (lo, hi):
        if len(c) > 1:
            r = np.roots(np.polysub(c, [bound]))
            cuts.update(float(z.real) for z in r if abs(z.imag) < 1e-9 and 0.0 < z.real < 1.0)
    return outside_between(c, np.polyint(c), sorted(cuts), lo, hi)


def outside_between(c, prim, edges: Sequence[float], lo: float, hi: float) -> float:
    """∫ over [edges[0], edges[-1]] of the part of ``c`` outside [lo, hi], where ``edges`` hold
    every crossing of lo and hi between them and ``prim`` is an antiderivative of ``c``."""
    total = 0.0
    for s0, s1 in zip(edges[:-1], edges[1:], strict=True):
        mid = _horner(c, 0.5 * (s0 + s1))
        area = _horner(prim, s1) - _horner(prim, s0)
        if mid > hi:
            total += area - hi * (s1 - s0)
        elif mid < lo:
            total += lo * (s1 - s0) - area
    return total


def _compose_affine(c: np.ndarray, d: float, s0: float) -> np.ndarray:
    """Coefficients (highest first) of p(s0 + d·x) for p = ``c`` (Horner on coefficient lists)."""
    d, s0 = float(d), float(s0)
    if d == 1.0 and s0 == 0.0:  # the identity (the common case: no event inside the piece)
        return np.asarray(c, float)
    out = [0.0]
    for ci in c:
        nxt = [d * o for o in out] + [0.0]
        for i in range(1, len(nxt)):
            nxt[i] += s0 * out[i - 1]
        nxt[-1] += float(ci)
        out = nxt
    return np.array(out[len(out) - len(c):] if len(out) > len(c) else out)


def _polyint(p: np.ndarray, k: float = 0.0) -> np.ndarray:
    """``np.polyint(p, k=k)`` (same arithmetic) without its overhead."""
    div = _INT_DIV.get(len(p))
    if div is None:
        div = _INT_DIV[len(p)] = np.arange(len(p), 0, -1)
    return np.concatenate((p / div, [k]))


def _plus_const(p: np.ndarray, k: float) -> np.ndarray:
    """``np.polyadd(p, [k])`` for a non-empty ``p``."""
    out = p.copy()
    out[-1] += k
    return out


def _clipped_subpieces(control: ControlHistory, k: int) -> list[tuple[float, float, list[np.ndarray]]]:
    """Piece ``k`` cut where a control row crosses its clip limit: (σ_a, σ_b, rows) with each row
    the applied (clipped) control as a polynomial in the local σ' ∈ [0, 1] of [σ_a, σ_b]."""
    rows = [np.asarray(r, float) for r in control.coeffs[k]]
    cuts = {0.0, 1.0}
    for c, lo, hi in zip(rows, control.lower, control.upper, strict=True):
        umin, umax = poly_range(c, lo, hi)
        if umin >= lo and umax <= hi:
            continue
        for bound in (lo, hi):
            r = np.roots(np.polysub(c, [bound])) if len(c) > 1 else []
            cuts.update(float(z.real) for z in r if abs(z.imag) < 1e-9 and 0.0 < z.real < 1.0)
    edges = sorted(cuts)
    out = []
    for s0, s1 in zip(edges[:-1], edges[1:], strict=True):
        if s1 - s0 <= 1e-12:
            continue
        mid = 0.5 * (s0 + s1)
        local = []
        for c, lo, hi in zip(rows, control.lower, control.upper, strict=True):
            um = _horner(c, mid)
            if um > hi:
                local.append(np.array([hi]))
            elif um < lo:
                local.append(np.array([lo]))
            elif s0 == 0.0 and s1 == 1.0:
                local.append(c)
            else:
                local.append(_compose_affine(c, s1 - s0, s0))
        out.append((s0, s1, local))
    return out


def _first_root_after(c: np.ndarray, s0: float, s1: float) -> list[float]:
    """Real roots of polynomial ``c`` in (s0, s1], ascending."""
    if len(c) < 2 or not np.any(c[:-1]):
        return []
    r = np.roots(np.trim_zeros(c, "f"))
    return sorted(float(z.real) for z in r if abs(z.imag) < 1e-9 and s0 + 1e-12 < z.real <= s1)


def _limited_state_event(u: np.ndarray, width: float, s0: float, x0: float, lo: float, hi: float,
                         held: int) -> tuple[float, int]:
    """Next event (σ, new hold state) of a rate-limited state ẋ = u (u a polynomial in σ, time =
    width·σ) from σ = s0, x(s0) = x0, bounds [lo, hi]; ``held`` = +1 / −1 while held at hi / lo.
    Returns (2.0, held) when nothing happens before σ = 1."""
    if held:
        # held at a bound until the rate turns inward
        umin, umax = poly_range(u, 0.0 if held > 0 else -np.inf, np.inf if held > 0 else 0.0)
        if (held > 0 and umin > 0) or (held < 0 and umax < 0):
            return 2.0, held
        for r in _first_root_after(u, s0, 1.0):
            if held * _horner(u, min(r + 1e-9, 1.0)) < 0:
                return r, 0
        return 2.0, held
    prim = _polyint(u * width)
    base = x0 - _horner(prim, s0)
    state = _plus_const(prim, base)
    xmin, xmax = poly_range(state, lo, hi)  # over all of [0, 1] ⊇ [s0, 1]: a cheap sufficient test
    if xmin > lo and xmax < hi:
        return 2.0, 0
    best, which = 2.0, 0
    for bound, sign in ((hi, 1), (lo, -1)):
        for r in _first_root_after(_plus_const(prim, base - bound), s0, 1.0):
            # it crosses (not just touches) the bound there
            if sign * _horner(u, r) > 0 or sign * (_horner(prim, min(r + 1e-7, 1.0)) + base - bound) > 0:
                if r < best:
                    best, which = r, sign
                break
    return best, which


def _held_at(x: float, u0: float, du0: float, lo: float, hi: float) -> int:
    """Hold state at the start of a piece: at a bound with the rate pushing outward."""
    tol = 1e-12 * max(1.0, abs(hi), abs(lo))
    if x >= hi - tol and (u0 > 0 or (u0 == 0 and du0 > 0)):
        return 1
    if x <= lo + tol and (u0 < 0 or (u0 == 0 and du0 < 0)):
        return -1
    return 0


class _PositionBatch:
    """x, y by Gauss–Legendre quadrature of v cos θ, v sin θ, batched over many polynomial segments
    (one vectorised evaluation instead of one per segment).  Segments are added in time order."""

    def __init__(self) -> None:
        self.segs: list[tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray]] = []

    def add(self, theta: np.ndarray, speed: np.ndarray, width: float, loc: np.ndarray, cols: np.ndarray) -> None:
        """Segment of ``width`` s with θ, v polynomials in its σ ∈ [0, 1]; ``loc`` sorted output σ
        ending with 1 (the segment end), ``cols`` the output columns of ``loc[:-1]``."""
        self.segs.append((theta, speed, width, loc, cols))

    def flush(self, xy0: np.ndarray, out: np.ndarray) -> np.ndarray:
        """Write x, y of every pending output column into ``out`` rows 0, 1; return the end x, y."""
        if not self.segs:
            return np.asarray(xy0, float)
        deg = max(max(len(t), len(v)) for t, v, *_ in self.segs)
        n_sub = [len(loc) for *_, loc, _ in self.segs]
        seg_of = np.repeat(np.arange(len(self.segs)), n_sub)
        ct = np.zeros((len(self.segs), deg))
        cv = np.zeros((len(self.segs), deg))
        for i, (t, v, *_rest) in enumerate(self.segs):
            ct[i, deg - len(t):] = t
            cv[i, deg - len(v):] = v
        locs = np.concatenate([loc for *_, loc, _ in self.segs])
        starts = np.concatenate([np.concatenate([[0.0], loc[:-1]]) for *_, loc, _ in self.segs])
        widths = np.array([w for _, _, w, _, _ in self.segs])[seg_of]
        half = 0.5 * (locs - starts)
        nodes = (0.5 * (locs + starts))[:, None] + half[:, None] * _GL_X[None, :]
        th = np.zeros_like(nodes)
        v = np.zeros_like(nodes)
        for j in range(deg):
            th = th * nodes + ct[seg_of, j][:, None]
            v = v * nodes + cv[seg_of, j][:, None]
        wts = (widths * half)[:, None] * _GL_W[None, :]
        x = xy0[0] + np.cumsum(np.sum(wts * v * np.cos(th), axis=1))
        y = xy0[1] + np.cumsum(np.sum(wts * v * np.sin(th), axis=1))
        ends = np.cumsum(n_sub) - 1
        keep = np.ones(len(locs), bool)
        keep[ends] = False
        cols = np.concatenate([c for *_, c in self.segs])
        out[0, cols] = x[keep]
        out[1, cols] = y[keep]
        self.segs.clear()
        return np.array([x[-1], y[-1]])


def _exact_subpiece(rows: list[np.ndarray], width: float, y: np.ndarray, speed_ctrl: bool,
                    limits: VehicleLimits, sig: np.ndarray, cols: np.ndarray, out: np.ndarray,
                    batch: _PositionBatch, max_events: int = 32,
                    event_sig: list[float] | None = None) -> np.ndarray | None:
    """θ, ω, v into ``out[2:5, cols]`` at the sorted σ ``sig`` ⊂ [0, 1] of a sub-piece of
    ``width`` s with the applied (clipped) control ``rows``, from state ``y`` (x, y unused); x, y
    go to ``batch``.  Exact: between limiter events (ω or v reaching its bound, or the rate turning
    back inward while held there) ω, θ, v are polynomials.  Returns the end state (x, y NaN: in
    the batch), or None after ``max_events`` events (``batch`` then holds part of the piece).
    ``event_sig``, if given, receives the σ of every limiter event."""
    w_max = limits.turn_rate_max_rad_s
    bounds = [(-w_max, w_max)]
    if speed_ctrl:
        bounds.append((limits.speed_min_m_s, limits.speed_max_m_s))
    y = np.array(y, float)
    held = []
    for i, (lo, hi) in enumerate(bounds):
        c = rows[i]
        du = float(c[-2]) if len(c) > 1 else 0.0  # u'(0)
        held.append(_held_at(y[3 + i], float(c[-1]), du, lo, hi))
    s0 = 0.0
    zero = np.zeros(1)
    for _ in range(max_events):
        events = [_limited_state_event(rows[i], width, s0, y[3 + i], lo, hi, held[i])
                  for i, (lo, hi) in enumerate(bounds)]
        s1 = min(1.0, min(e[0] for e in events))
        d = s1 - s0
        applied = [zero if held[i] else rows[i] for i in range(len(bounds))]
        if d > 0:
            aw = _compose_affine(applied[0], d, s0)
            omega = _polyint(aw * (width * d), y[3])
            theta = _polyint(omega * (width * d), y[2])
            if speed_ctrl:
                speed = _polyint(_compose_affine(applied[1], d, s0) * (width * d), y[4])
            else:
                speed = np.array([y[4]])
            last = s1 >= 1.0
            # sig is sorted: the output points in [s0, s1) ([s0, s1] on the last stretch)
            sel = slice(int(np.searchsorted(sig, s0, side="left")),
                        int(np.searchsorted(sig, s1, side="right" if last else "left")))
            loc = np.concatenate(((sig[sel] - s0) / d, [1.0]))
            c_sel = cols[sel]
            batch.add(theta, speed, width * d, loc, c_sel)
            if c_sel.size:
                out[2, c_sel] = _polyval(theta, loc[:-1])
                out[3, c_sel] = _polyval(omega, loc[:-1])
                out[4, c_sel] = _polyval(speed, loc[:-1])
            y = np.array([np.nan, np.nan, theta.sum(), omega.sum(), speed.sum()])
        if s1 >= 1.0:
            return y
        if event_sig is not None:
            event_sig.append(s1)
        for i, (lo, hi) in enumerate(bounds):
            t_ev, new = events[i]
            if t_ev == s1:
                held[i] = new
                if new:
                    y[3 + i] = hi if new > 0 else lo
        s0 = s1
    return None


def _piece_rhs(control: ControlHistory, k: int, speed_ctrl: bool, w_max: float, v_mid: float,
               v_half: float) -> Callable[[float, np.ndarray], list[float]]:
    """solve_ivp's right-hand side on piece ``k``: the clipped control (``ControlHistory.eval_in``)
    and the rate limiter (``_limit``) inlined on Python floats — the same arithmetic, without the
    per-call list building (this function runs ~10⁴ times per verification)."""
    a_k, w_k = control.starts[k], control.widths[k]
    c_psi = tuple(control.coeffs[k][0])
    lo_psi, hi_psi = control.lower[0], control.upper[0]
    if speed_ctrl:
        c_acc = tuple(control.coeffs[k][1])
        lo_acc, hi_acc = control.lower[1], control.upper[1]

    def rhs(t: float, s: np.ndarray) -> list[float]:
        _x, _y, th, om, v = s.tolist()
        sig = (t - a_k) / w_k
        psi = 0.0
        for c in c_psi:
            psi = psi * sig + c
        psi = lo_psi if psi < lo_psi else hi_psi if psi > hi_psi else psi
        if (om >= w_max and psi > 0.0) or (om <= -w_max and psi < 0.0):
            psi = 0.0
        acc = 0.0
        if speed_ctrl:
            for c in c_acc:
                acc = acc * sig + c
            acc = lo_acc if acc < lo_acc else hi_acc if acc > hi_acc else acc
            dv = v - v_mid
            if (dv >= v_half and acc > 0.0) or (dv <= -v_half and acc < 0.0):
                acc = 0.0
        return [v * cos(th), v * sin(th), om, psi, acc]

    return rhs


def reintegrate(control: ControlHistory, start_state: Sequence[float], duration_s: float,
                t_eval: np.ndarray, scenario: Scenario, limits: VehicleLimits, *, rtol: float = 1e-10,
                atol: float = 1e-9, method: str = "auto", events_out: list[float] | None = None,
                events_s: Sequence[float] | None = None) -> np.ndarray:
    """Integrate ẋ = v cos θ, ẏ = v sin θ, θ̇ = ω, ω̇ = ψ(t), v̇ = a(t); rows x, y, θ, ω, v at ``t_eval``.

    The applied control is the history's value, except that (like any autopilot's limiter) a rate
    that would drive ω beyond ±ω_max or v outside [v_min, v_max] is zeroed while the state sits
    at that limit.  Integrated piece by piece between control breaks (u may jump there):
    ``method="auto"`` exactly (polynomials between clip and limiter events + quadrature, see the
    module docstring), ``method="solve_ivp"`` by solve_ivp.

    ``events_out`` (a list), if given, receives the times (s) where the exact path cut a piece:
    clip crossings and limiter events — the points where the right-hand side is not smooth.
    ``events_s``, if given, are such times from an earlier exact run of the same history: solve_ivp
    then restarts there instead of stepping across the kink or jump (only where it restarts; the
    right-hand side and its limiter are unchanged, so wrong hints cost accuracy, never validity).
    """
    if method not in ("auto", "solve_ivp"):
        raise ValueError(f"reintegrate method must be 'auto' or 'solve_ivp', got {method!r}")
    speed_ctrl = scenario is Scenario.SPEED
    w_max = limits.turn_rate_max_rad_s
    v_mid = 0.5 * (limits.speed_max_m_s + limits.speed_min_m_s)
    v_half = 0.5 * (limits.speed_max_m_s - limits.speed_min_m_s)
    out = np.full((5, len(t_eval)), np.nan)
    y = np.array(start_state, float)
    xy_known = y[:2].copy()  # x, y at the start of the batch's pending segments
    batch = _PositionBatch()
    n = len(control.starts)
    hints = sorted(float(t) for t in events_s) if events_s is not None else None
    t_eval = np.asarray(t_eval, float)
    for k in range(n):
        a = control.starts[k]
        b = control.starts[k + 1] if k + 1 < n else max(control.t_end, duration_s)
        width = control.widths[k]
        last = k == n - 1

        rhs = _piece_rhs(control, k, speed_ctrl, w_max, v_mid, v_half)

        exact_ok = method == "auto" and abs(b - (a + width)) <= 1e-12 * max(1.0, abs(b))
        subs = _clipped_subpieces(control, k) if exact_ok else [(0.0, 1.0, [])]
        for i, (s0, s1, rows) in enumerate(subs):
            ta = a + s0 * width
            tb = b if i == len(subs) - 1 else a + s1 * width
            end_incl = last and i == len(subs) - 1
            sel = (t_eval >= ta) & ((t_eval <= tb) if end_incl else (t_eval < tb))
            if k == 0 and i == 0:
                sel |= t_eval < ta
            y_end = None
            if exact_ok:
                cols = np.nonzero(sel)[0]
                ts = np.clip(t_eval[cols], ta, tb)
                sig = (ts - ta) / (tb - ta)
                order = np.argsort(sig, kind="stable")
                mark = len(batch.segs)
                ev: list[float] | None = [] if events_out is not None else None
                y_end = _exact_subpiece(rows, tb - ta, y, speed_ctrl, limits, sig[order], cols[order], out,
                                        batch, event_sig=ev)
                if events_out is not None:
                    if i > 0:
                        events_out.append(ta)
                    events_out.extend(ta + e * (tb - ta) for e in ev)
                if y_end is None:
                    del batch.segs[mark:]
            if y_end is None:
                # too many limiter events (or solve_ivp was asked for): the rest of the piece by solve_ivp
                if np.isnan(y[0]):
                    y[:2] = batch.flush(xy_known, out)
                sel = (t_eval >= ta) & ((t_eval <= b) if last else (t_eval < b))
                if k == 0 and i == 0:
                    sel |= t_eval < ta
                cuts = [ta]
                if hints is not None:
                    lo_i = bisect.bisect_right(hints, ta + 1e-9)
                    hi_i = bisect.bisect_left(hints, b - 1e-9)
                    cuts.extend(hints[lo_i:hi_i])
                cuts.append(b)
                for j in range(len(cuts) - 1):
                    c0, c1 = cuts[j], cuts[j + 1]
                    # first trial step: the whole stretch (solve_ivp's error control shrinks it as
                    # needed) instead of its starting-step estimate, which is smaller than these
                    # pieces need: ~15 % fewer right-hand-side calls over the Chicago suite
                    kw = {"first_step": c1 - c0} if c1 > c0 else {}
                    sol = solve_ivp(rhs, (c0, c1), y, method="DOP853", rtol=rtol, atol=atol, dense_output=True,
                                    **kw)
                    if len(cuts) == 2:
                        sub = sel
                    else:
                        sub = sel & (t_eval >= c0) if j > 0 else sel.copy()
                        if j < len(cuts) - 2:
                            sub &= t_eval < c1
                    if sub.any():
                        out[:, sub] = sol.sol(np.clip(t_eval[sub], c0, c1))
                    y = sol.y[:, -1]
                xy_known = y[:2].copy()
                break
            if not np.isnan(y[0]):
                xy_known = y[:2].copy()
            y = y_end
    if batch.segs:
        batch.flush(xy_known, out)
    if n == 0:
        out[:] = np.asarray(start_state, float)[:, None]
    return out
