"""How (2): exact first and second derivatives of the LGR NLP, assembled from per-interval pieces.

CasADi's ``nlpsol`` would differentiate the whole NLP graph every time the mesh changes (every
refinement pass), which costs more than solving a warm-started pass.  The NLP is a sum of
intervals, though, and an interval of degree N depends on its own few variables only
(z = [vec X (nx × (N+1)), vec U (nu × N), τ_p]).  So the Jacobian of its defect, the gradient of its
control effort and the (upper-triangular) Hessian of λᵀ·defect + σ·effort are SX functions of
(z, q) built once per (scenario, limits, N) and cached; a pass maps them over its intervals and
scatters the nonzeros into the global sparse matrices with index arithmetic done in numpy.
Duplicates (the state point shared by neighbouring intervals, the phase duration shared by all of
a phase's intervals) are summed through a constant sparse matrix.  The result is given to
``nlpsol`` as its ``grad_f`` / ``jac_g`` / ``hess_lag`` functions: the same exact derivatives,
nothing left for it to differentiate.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class IntervalDerivatives:
    """Per-degree SX functions (inputs z, q = [c₀..c₃, h, T_ref], and for the Hessian λ, σ) and the
    local (row, col) patterns of their nonzero outputs."""

    jac: ca.Function          #: (z, q) → nonzeros of ∂defect/∂z
    jac_rows: np.ndarray
    jac_cols: np.ndarray
    grad: ca.Function         #: (z, q) → nonzeros of ∂effort/∂z
    grad_idx: np.ndarray
    hess: ca.Function         #: (z, q, λ, σ) → nonzeros of triu ∂²(λᵀ defect + σ effort)/∂z²
    hess_rows: np.ndarray
    hess_cols: np.ndarray


_DERIV_CACHE: dict[tuple, IntervalDerivatives] = {}


def interval_derivatives(key: tuple, interval_fn: ca.Function, nx: int, nu: int, n: int) -> IntervalDerivatives:
    """The cached :class:`IntervalDerivatives` of ``interval_fn`` (x, u, τ, c, h, T_ref) → (d, e)."""
    out = _DERIV_CACHE.get(key)
    if out is not None:
        return out
    nzx, nzu = nx * (n + 1), nu * n
    z = ca.SX.sym("z", nzx + nzu + 1)
    q = ca.SX.sym("q", 6)
    d, e = interval_fn(ca.reshape(z[:nzx], nx, n + 1), ca.reshape(z[nzx:nzx + nzu], nu, n), z[-1],
                       q[:4], q[4], q[5])
    lam = ca.SX.sym("lam", d.shape[0])
    sig = ca.SX.sym("sig")
    jac = ca.jacobian(d, z)
    grad = ca.jacobian(e, z)  # (1, nz), sparse
    hess = ca.triu(ca.hessian(ca.dot(lam, d) + sig * e, z)[0])
    jr, jc = jac.sparsity().get_triplet()
    _, gc = grad.sparsity().get_triplet()
    hr, hc = hess.sparsity().get_triplet()
    out = IntervalDerivatives(
        ca.Function(f"lgr{n}_jac", [z, q], [jac.nz[:]]), np.asarray(jr, int), np.asarray(jc, int),
        ca.Function(f"lgr{n}_grad", [z, q], [grad.nz[:]]), np.asarray(gc, int),
        ca.Function(f"lgr{n}_hess", [z, q, lam, sig], [hess.nz[:]]), np.asarray(hr, int), np.asarray(hc, int))
    _DERIV_CACHE[key] = out
    return out


def _scatter(n_rows: int, n_cols: int, rows: np.ndarray, cols: np.ndarray, values: Any) -> ca.MX:
    """Sparse MX with ``values`` (MX column, one per triplet) at (rows, cols), duplicates summed."""
    sp, mapping = ca.Sparsity.triplet(n_rows, n_cols, rows.tolist(), cols.tolist(), True)
    mapping = np.asarray(mapping, int)
    if sp.nnz() == len(mapping):  # no duplicates: a permutation
        perm = np.empty(len(mapping), int)
        perm[mapping] = np.arange(len(mapping))
        return ca.MX(sp, values[perm.tolist()])
    # one 1 per column, at row mapping[i]: built in compressed-column form directly
    m = len(mapping)
    summer = ca.DM(ca.Sparsity(sp.nnz(), m, list(range(m + 1)), mapping.tolist()), 1.0)
    return ca.MX(sp, ca.mtimes(summer, values))


def build_derivative_functions(w: ca.MX, par: ca.MX, groups: list[dict[str, Any]], link_rows: np.ndarray,
                               link_cols: np.ndarray, link_vals: np.ndarray, n_g: int, n_w: int,
                               tau_idx: np.ndarray, obj_scale: float, reg: float) -> dict[str, ca.Function]:
    """``grad_f`` / ``jac_g`` / ``hess_lag`` for ``nlpsol`` (see the module docstring).

    ``groups``: per degree, ``deriv`` (:class:`IntervalDerivatives`), ``z`` (global indices
    (nz, cnt) of each interval's z), ``q`` (parameter indices (6, cnt)), ``rows`` (first global
    defect row per interval, (cnt,)) and ``nd`` (defect length).  Links: constant Jacobian triplets.
    The objective is ``obj_scale`` · (Σ τ + ``reg`` Σ effort); the constraints are the defects
    followed by the (linear) links."""
    lam_f = ca.MX.sym("lam_f")
    lam_g = ca.MX.sym("lam_g", n_g)
    j_rows, j_cols, j_vals = [], [], []
    g_idx, g_vals = [], []
    h_rows, h_cols, h_vals = [], [], []
    for gr in groups:
        der: IntervalDerivatives = gr["deriv"]
        zi, qi, r0 = gr["z"], gr["q"], gr["rows"]
        cnt = zi.shape[1]
        zm = ca.reshape(w[zi.ravel(order="F").tolist()], zi.shape[0], cnt)
        qm = ca.reshape(par[qi.ravel(order="F").tolist()], 6, cnt)
        rows = (r0[None, :] + np.arange(gr["nd"])[:, None])
        lm = ca.reshape(lam_g[rows.ravel(order="F").tolist()], gr["nd"], cnt)
        jv = der.jac.map(cnt)(zm, qm)
        j_rows.append((r0[None, :] + der.jac_rows[:, None]).ravel(order="F"))
        j_cols.append(zi[der.jac_cols, :].ravel(order="F"))
        j_vals.append(ca.vec(jv))
        gv = der.grad.map(cnt)(zm, qm)
        g_idx.append(zi[der.grad_idx, :].ravel(order="F"))
        g_vals.append(reg * ca.vec(gv))
        hv = der.hess.map(cnt)(zm, qm, lm, lam_f * obj_scale * reg)
        hr, hc = zi[der.hess_rows, :], zi[der.hess_cols, :]
        h_rows.append(np.minimum(hr, hc).ravel(order="F"))  # global order is monotone in z: triu stays triu
        h_cols.append(np.maximum(hr, hc).ravel(order="F"))
        h_vals.append(ca.vec(hv))
    j_rows.append(link_rows)
    j_cols.append(link_cols)
    j_vals.append(ca.DM(link_vals))
    jac = _scatter(n_g, n_w, np.concatenate(j_rows), np.concatenate(j_cols), ca.vertcat(*j_vals))
    g_idx.append(tau_idx)
    g_vals.append(ca.DM.ones(len(tau_idx)))
    grad = obj_scale * ca.densify(_scatter(n_w, 1, np.concatenate(g_idx),
                                                 np.zeros(sum(len(a) for a in g_idx), int),
                                                 ca.vertcat(*g_vals)))
    hess = _scatter(n_w, n_w, np.concatenate(h_rows), np.concatenate(h_cols), ca.vertcat(*h_vals))
    return {"grad_f": grad, "jac_g": jac, "hess_lag": hess, "lam_f": lam_f, "lam_g": lam_g}


def assembled_derivatives(self: Any, w: ca.MX, par: ca.MX, obj: ca.MX, gg: ca.MX, groups: dict) -> dict:
    """nlpsol options ``grad_f`` / ``jac_g`` / ``hess_lag`` for the MX NLP of the transcription
    ``self`` (an :class:`~.collocation.LGRTranscription`; ``groups`` as built in its ``_build``),
    assembled from cached per-degree interval derivatives, so that ``nlpsol`` differentiates
    nothing."""
    pr = self.problem
    nx, nu, n_ph = pr.n_states, pr.n_controls, pr.n_phases
    dgroups = []
    for n, gr in sorted(groups.items()):
        cnt = len(gr["tau"])
        xi = np.asarray(gr["x"], int).reshape(cnt, nx * (n + 1)).T
        ui = np.asarray(gr["u"], int).reshape(cnt, nu * n).T
        zi = np.vstack([xi, ui, np.asarray(gr["tau"], int)[None, :]])
        qi = np.vstack([np.asarray(gr["c"], int).reshape(cnt, 4).T, np.asarray(gr["h"], int)[None, :],
                        np.zeros((1, cnt), int)])
        rows = np.array([self.defect_offsets[p][k] for p, k in gr["pk"]], int)
        key = (pr.scenario.value, pr.limits, n)
        der = interval_derivatives(key, self._interval_function(n), nx, nu, n)
        dgroups.append({"deriv": der, "z": zi, "q": qi, "rows": rows, "nd": nx * n})
    lr, lc, lv = self.link_triplets()
    tau_idx = np.array([o[2] for o in self.offsets], int)
    d = build_derivative_functions(w, par, dgroups, lr, lc, lv,
                                   int(gg.shape[0]), self.n_w, tau_idx, 1.0 / n_ph, self.regularization)
    lam_f, lam_g = d["lam_f"], d["lam_g"]
    return {
        "grad_f": ca.Function("nlp_grad_f", [w, par], [obj, d["grad_f"]], ["x", "p"], ["f", "grad_f_x"]),
        "jac_g": ca.Function("nlp_jac_g", [w, par], [gg, d["jac_g"]], ["x", "p"], ["g", "jac_g_x"]),
        "hess_lag": ca.Function("nlp_hess_l", [w, par, lam_f, lam_g], [d["hess_lag"]],
                                ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
    }
