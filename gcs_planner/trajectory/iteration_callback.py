"""IPOPT iteration progress forwarded to Python (the solver's ``iteration_callback``)."""

from __future__ import annotations

from collections.abc import Callable

import casadi as ca
import numpy as np

ProgressFn = Callable[[int, float, float], None]


class IterationCallback(ca.Callback):
    """Forwards IPOPT iterations to a Python callable (iteration, objective, infeasibility)."""

    def __init__(self, name: str, nx: int, ng: int, npar: int) -> None:
        ca.Callback.__init__(self)
        self.nx, self.ng, self.npar = nx, ng, npar
        self.target: ProgressFn | None = None
        self.scale = 1.0
        self.iteration = 0
        self.construct(name, {})

    def get_n_in(self) -> int:
        return ca.nlpsol_n_out()

    def get_n_out(self) -> int:
        return 1

    def get_name_in(self, i: int) -> str:
        return ca.nlpsol_out(i)

    def get_name_out(self, i: int) -> str:
        return "ret"

    def get_sparsity_in(self, i: int) -> ca.Sparsity:
        n = ca.nlpsol_out(i)
        if n == "f":
            return ca.Sparsity.scalar()
        if n in ("x", "lam_x"):
            return ca.Sparsity.dense(self.nx)
        if n in ("g", "lam_g"):
            return ca.Sparsity.dense(self.ng)
        if n == "lam_p":
            return ca.Sparsity.dense(self.npar)
        return ca.Sparsity(0, 0)

    def eval(self, arg: list) -> list:
        self.iteration += 1
        if self.target is not None:
            g = np.asarray(arg[ca.nlpsol_out().index("g")]).ravel()
            f = float(arg[ca.nlpsol_out().index("f")])
            self.target(self.iteration, f * self.scale, float(np.abs(g).max()) if g.size else 0.0)
        return [0]
