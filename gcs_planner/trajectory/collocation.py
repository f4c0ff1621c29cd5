"""How (1): Legendre–Gauss–Radau (LGR) collocation of the multi-phase problem, CasADi + IPOPT.

Each phase's normalised time s ∈ [0, 1] is split into mesh intervals; interval k with N_k
collocation points carries N_k + 1 state points (the N_k LGR points, left end included, and the
non-collocated right end, shared with the next interval) and N_k control points.  The defect
``X Dᵀ = (T_p h_k / 2) f(X, U)`` is imposed at the collocation points (GPOPS-II's
"RPM-differential" form).  Phase links (eq. 40 through the shared edge) are equality constraints;
start/goal/junction weights and every path bound are variable bounds.

The compiled solver depends only on the *structure* (scenario, degrees per interval per phase,
link vertex maps); triangle coefficients, interval widths and the time scale are NLP parameters.
Solvers are cached on that structure, so repeated solves with equal structure (a re-solve, the
same corridor again, a refinement pass that changed nothing) reuse one compiled solver.

Building a pass's solver is cheap (≈15 ms on Chicago): one SX function per interval degree
(cached across passes and queries) is mapped over that degree's intervals in an MX graph for
f and g, and the exact gradient, Jacobian and Hessian are assembled from cached per-degree
interval derivatives (:mod:`.derivatives`) and handed to ``nlpsol`` — it differentiates nothing.
``expand=True`` instead inlines everything into one flat SX graph that CasADi differentiates
(faster evaluations, slower builds).
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from gcs_planner.trajectory.derivatives import assembled_derivatives
from gcs_planner.trajectory.iteration_callback import IterationCallback, ProgressFn
from gcs_planner.trajectory.problem import OptimalControlProblem

log = logging.getLogger(__name__)


# ---------------------------------------------------------------------- LGR numerics
@lru_cache(maxsize=64)
def lgr_points(n: int) -> np.ndarray:
    """The ``n`` LGR points on [-1, 1): roots of P_{n-1} + P_n (τ₀ = -1 included)."""
    if n < 1:
        raise ValueError(f"LGR needs n >= 1 points, got {n}")
    if n == 1:
        return np.array([-1.0])
    c = np.zeros(n + 1)
    c[n - 1] = 1.0
    c[n] = 1.0
    r = np.sort(np.real(np.polynomial.legendre.legroots(c)))
    r[0] = -1.0
    return r


def barycentric_weights(nodes: np.ndarray) -> np.ndarray:
    """Barycentric interpolation weights of ``nodes``."""
    diff = nodes[:, None] - nodes[None, :]
    np.fill_diagonal(diff, 1.0)
    return 1.0 / diff.prod(axis=1)


def lagrange_matrix(nodes: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Matrix L (len(points), len(nodes)) with L @ values = interpolant at ``points``."""
    nodes = np.asarray(nodes, float)
    points = np.atleast_1d(np.asarray(points, float))
    w = barycentric_weights(nodes)
    diff = points[:, None] - nodes[None, :]
    exact = np.abs(diff) <= 1e-14  # np.isclose(diff, 0, atol=1e-14, rtol=0) without its overhead
    diff[exact] = 1.0
    terms = w[None, :] / diff
    out = terms / terms.sum(axis=1, keepdims=True)
    rows = exact.any(axis=1)
    out[rows] = exact[rows].astype(float)
    return out


@lru_cache(maxsize=64)
def lgr_diff_matrix(n: int) -> np.ndarray:
    """D (n, n+1): derivatives at the n LGR points of the interpolant through LGR + {1}."""
    nodes = np.append(lgr_points(n), 1.0)
    w = barycentric_weights(nodes)
    m = len(nodes)
    full = np.zeros((m, m))
    for i in range(m):
        for j in range(m):
            if i != j:
                full[i, j] = (w[j] / w[i]) / (nodes[i] - nodes[j])
        full[i, i] = -full[i].sum()
    return full[:n]


@lru_cache(maxsize=64)
def lgr_quadrature_weights(n: int) -> np.ndarray:
    """Quadrature weights of the n LGR points on [-1, 1]."""
    a = np.linalg.inv(lgr_diff_matrix(n)[:, 1:])
    return a[-1].copy()


@lru_cache(maxsize=64)
def _control_fit_matrix(n: int) -> np.ndarray:
    """A (n, n): values at the n LGR points (σ = (τ + 1)/2) @ A = power-basis coefficients in σ,
    highest first, of the interpolating polynomial of degree n − 1."""
    sig = (lgr_points(n) + 1.0) / 2.0
    return np.linalg.inv(np.vander(sig, n)).T


@lru_cache(maxsize=64)
def _dense_matrix(n: int, per_point: int) -> tuple[np.ndarray, np.ndarray]:
    sig = np.arange(per_point * n) / (per_point * n)
    return sig, lagrange_matrix(np.append(lgr_points(n), 1.0), 2.0 * sig - 1.0).T


# ---------------------------------------------------------------------- mesh description
@dataclass(frozen=True)
class PhaseMesh:
    """Mesh of one phase: interval widths (fractions of the phase, sum 1) and LGR degrees."""

    fractions: tuple[float, ...]
    degrees: tuple[int, ...]

    def __post_init__(self) -> None:
        if len(self.fractions) != len(self.degrees) or not self.fractions:
            raise ValueError("PhaseMesh.fractions and .degrees must be non-empty and equally long")
        if abs(sum(self.fractions) - 1.0) > 1e-9 or min(self.fractions) <= 0:
            raise ValueError(f"PhaseMesh.fractions must be > 0 and sum to 1, got {self.fractions}")

    @classmethod
    def uniform(cls, n_intervals: int, degree: int) -> PhaseMesh:
        return cls(tuple([1.0 / n_intervals] * n_intervals), tuple([degree] * n_intervals))

    @property
    def n_collocation(self) -> int:
        return int(sum(self.degrees))

    def breaks(self) -> np.ndarray:
        b = np.concatenate([[0.0], np.cumsum(self.fractions)])
        b[-1] = 1.0
        return b

    def state_points(self) -> np.ndarray:
        """Normalised times s ∈ [0, 1] of the M + 1 state points."""
        b = self.breaks()
        pts = [b[k] + (lgr_points(n) + 1.0) / 2.0 * self.fractions[k] for k, n in enumerate(self.degrees)]
        return np.concatenate(pts + [[1.0]])

    def column_widths(self) -> np.ndarray:
        """Interval width h_k repeated per collocation column (length M)."""
        return np.repeat(np.asarray(self.fractions), self.degrees)

    def diff_matrix(self) -> np.ndarray:
        """Block matrix (M, M+1) of the per-interval LGR differentiation matrices."""
        m = self.n_collocation
        d = np.zeros((m, m + 1))
        r = 0
        for n in self.degrees:
            d[r:r + n, r:r + n + 1] = lgr_diff_matrix(n)
            r += n
        return d


@dataclass
class PhaseSolution:
    """A phase's solution in scaled variables on its mesh."""

    mesh: PhaseMesh
    x: np.ndarray          #: (nx, M+1) scaled states at the state points
    u: np.ndarray          #: (nu, M) scaled controls at the collocation points
    duration_s: float

    def state_points(self) -> np.ndarray:
        return self.mesh.state_points()

    def interval(self, k: int) -> tuple[np.ndarray, np.ndarray, int]:
        """States (nx, N+1), controls (nu, N) and degree N of interval ``k``."""
        start = int(sum(self.mesh.degrees[:k]))
        n = self.mesh.degrees[k]
        return self.x[:, start:start + n + 1], self.u[:, start:start + n], n

    def evaluate(self, s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Interpolated scaled state (nx, k) and control (nu, k) at normalised times ``s``."""
        s = np.clip(np.atleast_1d(np.asarray(s, float)), 0.0, 1.0)
        b = self.mesh.breaks()
        k_of = np.clip(np.searchsorted(b, s, side="right") - 1, 0, len(self.mesh.degrees) - 1)
        xo = np.empty((self.x.shape[0], len(s)))
        uo = np.empty((self.u.shape[0], len(s)))
        for k in np.unique(k_of):
            sel = k_of == k
            xk, uk, n = self.interval(int(k))
            tau = 2.0 * (s[sel] - b[k]) / self.mesh.fractions[k] - 1.0
            xo[:, sel] = xk @ lagrange_matrix(np.append(lgr_points(n), 1.0), tau).T
            uo[:, sel] = uk @ lagrange_matrix(lgr_points(n), tau).T
        return xo, uo

    def dense_states(self, per_point: int = 2) -> tuple[np.ndarray, np.ndarray]:
        """Normalised times and scaled states on a fixed grid of ``per_point``·N points per
        interval (right end of the phase included)."""
        b = self.mesh.breaks()
        ss, xs = [], []
        for k, h in enumerate(self.mesh.fractions):
            xk, _, n = self.interval(k)
            sig, mat = _dense_matrix(n, per_point)
            ss.append(b[k] + h * sig)
            xs.append(xk @ mat)
        ss.append([1.0])
        xs.append(self.x[:, -1:])
        return np.concatenate(ss), np.hstack(xs)

    def control_pieces(self) -> list[tuple[float, float, np.ndarray]]:
        """(s_start, s_end, coefficients (nu, N) in σ ∈ [0, 1], highest first) per interval:
        the Lagrange polynomial through the collocated controls."""
        b = self.mesh.breaks()
        out = []
        for k in range(len(self.mesh.degrees)):
            _, uk, n = self.interval(k)
            out.append((float(b[k]), float(b[k + 1]), uk @ _control_fit_matrix(n)))
        return out


@dataclass
class NlpOutcome:
    phases: list[PhaseSolution]
    objective_s: float
    iterations: int
    status: str
    success: bool
    w: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    solve_time_s: float
    build_time_s: float




# ---------------------------------------------------------------------- transcription
DEFAULT_IPOPT = {
    "tol": 1e-6,
    "acceptable_tol": 1e-4,
    "acceptable_iter": 5,
    "max_iter": 1000,
    "linear_solver": "mumps",
    "print_level": 0,
    "sb": "yes",
    "mu_strategy": "adaptive",
    # AMD ordering: for these banded KKT systems ~7 % faster a solve than MUMPS's automatic choice,
    # same iterates (Chicago, both scenarios)
    "mumps_pivot_order": 0,
}


@dataclass
class _Compiled:
    solver: ca.Function
    callback: IterationCallback | None
    n_w: int
    n_g: int
    build_time_s: float


A_WEIGHT = 1.0  # relative regularization weight of the speed rate
EXPAND = False  # MX + map (cheapest build + first solve per pass); True: one flat SX graph
_SOLVER_CACHE: dict[tuple, _Compiled] = {}
_INTERVAL_CACHE: dict[tuple, ca.Function] = {}
#: MX path: give nlpsol exact derivatives assembled from cached per-interval ones (see
#: :mod:`.derivatives`) instead of letting it differentiate the whole graph on every pass.
CUSTOM_DERIVATIVES = True
_CACHE_MAX = 16


def _structure_key(problem: OptimalControlProblem, meshes: list[PhaseMesh], with_cb: bool,
                   ipopt: dict, reg: float) -> tuple:
    links = tuple((lk.opp_prev, lk.opp_next, lk.shared_prev, lk.shared_next) for lk in problem.links)
    return (problem.scenario.value, problem.limits, tuple(m.degrees for m in meshes), links, with_cb,
            tuple(sorted(ipopt.items())), reg)


class LGRTranscription:
    """The NLP of ``problem`` on ``meshes`` (one :class:`PhaseMesh` per phase)."""

    def __init__(self, problem: OptimalControlProblem, meshes: list[PhaseMesh], *,
                 ipopt_options: dict | None = None, with_progress: bool = False,
                 regularization: float = 1e-4, expand: bool = EXPAND) -> None:
        if len(meshes) != problem.n_phases:
            raise ValueError(f"need one mesh per phase ({problem.n_phases}), got {len(meshes)}")
        self.problem = problem
        self.meshes = list(meshes)
        self.ipopt = {**DEFAULT_IPOPT, **(ipopt_options or {})}
        self.regularization = float(regularization)
        self.expand = bool(expand)
        nx, nu = problem.n_states, problem.n_controls
        self.offsets = []
        off = 0
        for m in self.meshes:
            ox = off
            ou = ox + nx * (m.n_collocation + 1)
            ot = ou + nu * m.n_collocation
            self.offsets.append((ox, ou, ot))
            off = ot + 1
        self.n_w = off
        self.defect_offsets = self._defect_layout()
        key = _structure_key(problem, self.meshes, with_progress, self.ipopt, self.regularization) + (self.expand,)
        compiled = _SOLVER_CACHE.get(key)
        self.cache_hit = compiled is not None
        if compiled is None:
            compiled = self._build(with_progress)
            if len(_SOLVER_CACHE) >= _CACHE_MAX:
                _SOLVER_CACHE.pop(next(iter(_SOLVER_CACHE)))
            _SOLVER_CACHE[key] = compiled
        self.compiled = compiled

    def _defect_layout(self) -> list[list[int]]:
        """Per phase, per interval: index in g of its first defect entry (the interval's defect is
        the (nx, N) matrix, column-major); the phase links follow all defects (``link_offset``)."""
        nx = self.problem.n_states
        layout: list[list[int]] = [[] for _ in self.meshes]
        pos = 0
        if self.expand:  # phase by phase
            for p, m in enumerate(self.meshes):
                for n in m.degrees:
                    layout[p].append(pos)
                    pos += nx * n
        else:  # grouped by degree (ascending), phase-major inside a group
            for n in sorted({d for m in self.meshes for d in m.degrees}):
                for p, m in enumerate(self.meshes):
                    for k, d in enumerate(m.degrees):
                        if d == n:
                            layout[p].append((k, pos))
                            pos += nx * n
            layout = [[o for _, o in sorted(ph)] for ph in layout]
        self.link_offset = pos
        return layout

    def link_triplets(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rows, cols, values) of the linear phase links in g (rows from ``link_offset``): per link
        the two shared vertices' weights, then heading, heading rate (and speed), end of phase p
        minus start of phase p + 1."""
        nx = self.problem.n_states
        lr: list[int] = []
        lc: list[int] = []
        lv: list[float] = []
        row = self.link_offset
        for p, lk in enumerate(self.problem.links):
            end_p = self.offsets[p][1] - nx
            start_n = self.offsets[p + 1][0]
            pairs = list(zip(lk.shared_prev, lk.shared_next, strict=True)) + [(j, j) for j in range(3, nx)]
            for i_prev, i_next in pairs:
                lr += [row, row]
                lc += [end_p + i_prev, start_n + i_next]
                lv += [1.0, -1.0]
                row += 1
        return np.array(lr, int), np.array(lc, int), np.array(lv, float)

    # ---------------------------------------------------------------- symbolic NLP
    def _interval_function(self, n: int) -> ca.Function:
        """SX defect and control-effort of one interval of degree ``n`` (cached: it depends only on
        the scenario, the limits and ``n``)."""
        key = (self.problem.scenario.value, self.problem.limits, n)
        fn = _INTERVAL_CACHE.get(key)
        if fn is None:
            fn = _INTERVAL_CACHE[key] = self._make_interval_function(n)
        return fn

    def _make_interval_function(self, n: int) -> ca.Function:
        pr = self.problem
        nx, nu = pr.n_states, pr.n_controls
        xk = ca.SX.sym("x", nx, n + 1)
        uk = ca.SX.sym("u", nu, n)
        tau = ca.SX.sym("tau")
        c = ca.SX.sym("c", 4)
        h = ca.SX.sym("h")
        t_ref = ca.SX.sym("t_ref")
        f = ca.vertcat(*pr.rhs_scaled([c[0], c[1], c[2], c[3]], xk[:, :n], uk, lib=ca))
        defect = ca.mtimes(xk, ca.sparsify(ca.DM(lgr_diff_matrix(n).T))) - (0.5 * t_ref * tau * h) * f
        wq = ca.DM(lgr_quadrature_weights(n)).T
        # per-control weights: the speed rate is free wherever v sits at a bound, so it gets a
        # larger (still small) weight to pick the quiet solution there
        cw = ca.DM([1.0, A_WEIGHT][:nu])
        effort = 0.5 * tau * h * ca.sum1(cw * ca.mtimes(wq, (uk * uk).T).T)
        return ca.Function(f"lgr{n}", [xk, uk, tau, c, h, t_ref], [ca.vec(defect), effort])

    def _build(self, with_progress: bool) -> _Compiled:
        """The NLP: one SX interval function per degree (cached across builds), either inlined into
        one flat SX graph (``expand``, the default: cheap to differentiate, fast to evaluate) or
        mapped over all intervals of that degree in an MX graph."""
        t0 = time.perf_counter()
        pr = self.problem
        nx, nu, n_ph = pr.n_states, pr.n_controls, pr.n_phases
        n_int = sum(len(m.degrees) for m in self.meshes)
        n_par = 1 + 4 * n_ph + n_int
        sym = ca.SX if self.expand else ca.MX
        w = sym.sym("w", self.n_w)
        par = sym.sym("p", n_par)
        g = []
        effort = []
        if self.expand:
            hk = 1 + 4 * n_ph
            for p, m in enumerate(self.meshes):
                ox, ou, ot = self.offsets[p]
                c = par[1 + 4 * p:5 + 4 * p]
                col = 0
                for n in m.degrees:
                    d, e = self._interval_function(n)(
                        ca.reshape(w[ox + nx * col:ox + nx * (col + n + 1)], nx, n + 1),
                        ca.reshape(w[ou + nu * col:ou + nu * (col + n)], nu, n), w[ot], c, par[hk], par[0])
                    g.append(d)
                    effort.append(e)
                    hk += 1
                    col += n
        else:
            groups: dict[int, dict[str, list]] = {}
            hk = 1 + 4 * n_ph
            for p, m in enumerate(self.meshes):
                ox, ou, ot = self.offsets[p]
                col = 0
                for k, n in enumerate(m.degrees):
                    gr = groups.setdefault(n, {"x": [], "u": [], "tau": [], "c": [], "h": [], "pk": []})
                    gr["pk"].append((p, k))
                    gr["x"].extend(range(ox + nx * col, ox + nx * (col + n + 1)))
                    gr["u"].extend(range(ou + nu * col, ou + nu * (col + n)))
                    gr["tau"].append(ot)
                    gr["c"].extend(range(1 + 4 * p, 5 + 4 * p))
                    gr["h"].append(hk)
                    hk += 1
                    col += n
            for n, gr in sorted(groups.items()):
                cnt = len(gr["tau"])
                fm = self._interval_function(n).map(cnt)
                d, e = fm(ca.reshape(w[gr["x"]], nx, (n + 1) * cnt), ca.reshape(w[gr["u"]], nu, n * cnt),
                          ca.reshape(w[gr["tau"]], 1, cnt), ca.reshape(par[gr["c"]], 4, cnt),
                          ca.reshape(par[gr["h"]], 1, cnt), par[0])
                g.append(ca.vec(d))
                effort.append(ca.sum2(e))
        if pr.links:  # eq. 40 through the shared edges: one constant sparse matrix times w
            lr, lc, lv = self.link_triplets()
            link = ca.DM.triplet((lr - self.link_offset).tolist(), lc.tolist(), ca.DM(lv),
                                 int(lr.max()) + 1 - self.link_offset, self.n_w)
            g.append(ca.mtimes(link, w))
        taus = w[[o[2] for o in self.offsets]]
        obj = (ca.sum1(taus) + self.regularization * ca.sum1(ca.vertcat(*effort))) / n_ph
        gg = ca.vertcat(*g)
        nlp = {"x": w, "p": par, "f": obj, "g": gg}
        # no_nlp_grad / calc_lam_p: skip derivative functions nothing here uses (faster build)
        opts: dict = {"ipopt": dict(self.ipopt), "print_time": False, "no_nlp_grad": True,
                      "calc_lam_p": False}
        if not self.expand and CUSTOM_DERIVATIVES:
            opts.update(assembled_derivatives(self, w, par, obj, gg, groups))
        n_par = int(par.shape[0])
        cb = None
        if with_progress:
            cb = IterationCallback(f"lgr_cb_{id(self)}", self.n_w, gg.shape[0], n_par)
            opts["iteration_callback"] = cb
        solver = ca.nlpsol("lgr", "ipopt", nlp, opts)
        bt = time.perf_counter() - t0
        log.debug("LGR NLP built: %d variables, %d constraints, %.3f s", self.n_w, gg.shape[0], bt)
        return _Compiled(solver, cb, self.n_w, int(gg.shape[0]), bt)

    # ---------------------------------------------------------------- numeric pieces
    def parameters(self, t_ref_s: float) -> np.ndarray:
        pr = self.problem
        parts = [np.array([t_ref_s])]
        parts += [pr.coeff_vector(p) for p in range(pr.n_phases)]
        parts += [np.asarray(m.fractions) for m in self.meshes]
        return np.concatenate(parts)

    def bounds(self, t_ref_s: float) -> tuple[np.ndarray, np.ndarray]:
        pr = self.problem
        lbx = np.empty(self.n_w)
        ubx = np.empty(self.n_w)
        ulo, uhi = pr.control_bounds()
        for p, m in enumerate(self.meshes):
            mm = m.n_collocation
            ox, ou, ot = self.offsets[p]
            xl, xh = pr.state_bound_columns(p, mm + 1)
            lbx[ox:ou] = xl.ravel(order="F")
            ubx[ox:ou] = xh.ravel(order="F")
            lbx[ou:ot] = np.repeat(ulo[:, None], mm, axis=1).ravel(order="F")
            ubx[ou:ot] = np.repeat(uhi[:, None], mm, axis=1).ravel(order="F")
            lbx[ot] = 0.0
            ubx[ot] = pr.duration_max_s[p] / t_ref_s
        return lbx, ubx

    def pack(self, phases: list[PhaseSolution], t_ref_s: float) -> np.ndarray:
        w = np.empty(self.n_w)
        for p, ph in enumerate(phases):
            ox, ou, ot = self.offsets[p]
            w[ox:ou] = ph.x.ravel(order="F")
            w[ou:ot] = ph.u.ravel(order="F")
            w[ot] = ph.duration_s / t_ref_s
        return w

    def unpack(self, w: np.ndarray, t_ref_s: float) -> list[PhaseSolution]:
        pr = self.problem
        nx, nu = pr.n_states, pr.n_controls
        out = []
        for p, m in enumerate(self.meshes):
            ox, ou, ot = self.offsets[p]
            mm = m.n_collocation
            out.append(PhaseSolution(m, w[ox:ou].reshape((nx, mm + 1), order="F").copy(),
                                     w[ou:ot].reshape((nu, mm), order="F").copy(),
                                     float(w[ot] * t_ref_s)))
        return out

    # ---------------------------------------------------------------- solve
    def solve(self, guess: list[PhaseSolution], *, t_ref_s: float, lam_x: np.ndarray | None = None,
              lam_g: np.ndarray | None = None, progress: ProgressFn | None = None) -> NlpOutcome:
        c = self.compiled
        lbx, ubx = self.bounds(t_ref_s)
        x0 = np.clip(self.pack(guess, t_ref_s), lbx, ubx)
        args = {"x0": x0, "p": self.parameters(t_ref_s), "lbx": lbx, "ubx": ubx,
                "lbg": np.zeros(c.n_g), "ubg": np.zeros(c.n_g)}
        if lam_x is not None and lam_g is not None:
            args["lam_x0"] = lam_x
            args["lam_g0"] = lam_g
        if c.callback is not None:
            c.callback.target = progress
            c.callback.iteration = 0
            c.callback.scale = t_ref_s * self.problem.n_phases
        t0 = time.perf_counter()
        res = c.solver(**args)
        st = time.perf_counter() - t0
        stats = c.solver.stats()
        w = np.asarray(res["x"]).ravel()
        phases = self.unpack(w, t_ref_s)
        return NlpOutcome(
            phases=phases,
            objective_s=float(sum(ph.duration_s for ph in phases)),
            iterations=int(stats.get("iter_count", -1)),
            status=str(stats.get("return_status", "unknown")),
            success=bool(stats.get("success", False)),
            w=w, lam_x=np.asarray(res["lam_x"]).ravel(), lam_g=np.asarray(res["lam_g"]).ravel(),
            solve_time_s=st, build_time_s=0.0 if self.cache_hit else c.build_time_s,
        )


def is_acceptable(status: str) -> bool:
    """IPOPT statuses that give a usable (locally optimal) point."""
    return status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")


def finite_or(value: float, default: float) -> float:
    return value if math.isfinite(value) else default
