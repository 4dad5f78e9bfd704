"""The balancing QP's solvers in Python, one class per backend, one interface:
solve(lo, hi) -> QpOutcome(status, f, iterations), reset() for a cold start.

    min s f'f  s.t.  lo <= Aqp f <= hi       (Algorithm 1; S = s I, s > 0)

"osqp": ADMM with the settings shared with the generated solver (codegen/qp.py).
"daqp": the dual active-set method of DAQP, exact (up to its primal_tol); this
reference sets it up once and only changes the bounds, like the generated C.
"riccati": the structured backend's interior-point method with its exact polish
(pendubot.reference.qp_riccati; the C runs it on the stage form), cold every solve.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from pendubot_codegen.design import Design
from pendubot_codegen.qp import osqp_settings, qp_matrices

from pendubot.reference.status import Status


class QpOutcome(NamedTuple):
    status: Status
    f: np.ndarray
    iterations: int


class OsqpQp:
    name = "osqp"

    def __init__(self, design: Design, **overrides):
        import osqp
        self._osqp = osqp
        self.d = design
        P, A = qp_matrices(design)
        settings = osqp_settings(design)
        settings.update(overrides)
        self.solver = osqp.OSQP()
        # bounds at x = 0 just to set up; every solve replaces l and u
        self.solver.setup(P, np.zeros(design.N), A, design.lo.copy(), design.hi.copy(), **settings)

    def reset(self) -> None:
        self.solver.warm_start(x=np.zeros(self.d.N), y=np.zeros(self.d.n_rows))

    def solve(self, lo, hi) -> QpOutcome:
        S = self._osqp.SolverStatus
        self.solver.update(l=lo, u=hi)
        res = self.solver.solve(raise_error=False)
        f = np.asarray(res.x, float)
        st = res.info.status_val
        # the status first (as the C glue): OSQP writes NaN into x when it proves infeasibility
        if st in (S.OSQP_PRIMAL_INFEASIBLE, S.OSQP_PRIMAL_INFEASIBLE_INACCURATE):
            status = Status.QP_INFEASIBLE
        elif st in (S.OSQP_MAX_ITER_REACHED, S.OSQP_SOLVED_INACCURATE):
            # OSQP says "solved inaccurate" only when it stopped at the cap
            status = Status.QP_MAX_ITER
        elif st != S.OSQP_SOLVED:
            status = Status.QP_FAILED
        elif not np.all(np.isfinite(f)):
            status = Status.QP_NONFINITE
        else:
            status = Status.OK
        return QpOutcome(status, f, int(res.info.iter))


class DaqpQp:
    name = "daqp"

    def __init__(self, design: Design, max_iter: int | None = None, primal_tol: float | None = None):
        import daqp
        so = design.config.solver
        self.d = design
        self.H = 2.0 * design.s * np.eye(design.N)
        self.A = np.ascontiguousarray(design.Aqp)
        self.settings = dict(primal_tol=so.primal_tol if primal_tol is None else primal_tol,
                             iter_limit=so.max_iter if max_iter is None else max_iter)
        self._daqp = daqp
        self.model = None

    def reset(self) -> None:
        self.model = None

    def new_model(self, lo, hi):
        """A daqp.Model of this QP with bounds lo, hi, cold, with these settings."""
        model, _flag = self._setup(lo, hi)
        return model

    def _setup(self, lo, hi):
        model = self._daqp.Model()
        # DAQP takes the upper bounds first
        flag, _ = model.setup(self.H, np.zeros(self.d.N), self.A, np.array(hi, float),
                              np.array(lo, float), np.zeros(self.d.n_rows, dtype=np.intc))
        model.settings = self.settings
        return model, flag

    @staticmethod
    def _apart(lo, hi):
        """The bounds with every row whose two bounds coincide (an absurd state, ~1e16
        times the bounds' width, rounds lo and hi to one number) moved one ulp apart.
        DAQP's setup and update take such a row for an equality, and refuse an
        inconsistent set of them (exit -6) before any iteration; the C never marks
        equalities (it has no setup) and its dual active-set iterations run on them
        as inequalities. One ulp keeps the numbers and gives the same iterations."""
        same = hi - lo <= 0.0
        if not np.any(same):
            return lo, hi
        lo, hi = lo.copy(), hi.copy()
        lo[same] = np.nextafter(lo[same], -np.inf)
        hi[same] = np.nextafter(hi[same], np.inf)
        return lo, hi

    def solve(self, lo, hi) -> QpOutcome:
        lo = np.ascontiguousarray(lo, float)
        hi = np.ascontiguousarray(hi, float)
        lo, hi = self._apart(lo, hi)
        if self.model is None:
            self.model, flag = self._setup(lo, hi)
        else:
            flag = self.model.update(bupper=hi.copy(), blower=lo.copy())
        if flag < 0:
            # DAQP refused the bounds before iterating (the C has no such step): the
            # model is not usable; the next solve sets up a fresh one
            self.model = None
            return QpOutcome(Status.QP_FAILED, np.full(self.d.N, np.nan), 0)
        x, _fval, flag, info = self.model.solve()
        f = np.asarray(x, float).copy()
        if not np.all(np.isfinite(f)):
            status = Status.QP_NONFINITE
        elif flag == 1:
            status = Status.OK
        elif flag == -4:
            status = Status.QP_MAX_ITER
        elif flag == -1:
            status = Status.QP_INFEASIBLE
        else:
            status = Status.QP_FAILED
        return QpOutcome(status, f, int(info["iterations"]))


class RiccatiQp:
    name = "riccati"

    def __init__(self, design: Design, max_iter: int | None = None):
        from pendubot.reference.qp_riccati import RiccatiIpm
        so = design.config.solver
        self.ipm = RiccatiIpm(design.s, design.Aqp, so.max_iter if max_iter is None else max_iter)

    def reset(self) -> None:
        pass

    def solve(self, lo, hi) -> QpOutcome:
        status, f, it = self.ipm.solve(lo, hi)
        return QpOutcome(status, np.asarray(f, float), int(it))


def make_qp(design: Design, backend: str | None = None, **overrides):
    """The Python solver of the configured backend (or the one named)."""
    backend = backend or design.config.solver.backend
    if backend == "osqp":
        return OsqpQp(design, **overrides)
    if backend == "daqp":
        return DaqpQp(design, **overrides)
    if backend == "riccati":
        return RiccatiQp(design, **overrides)
    raise ValueError(f"backend = {backend!r}: must be 'daqp', 'osqp' or 'riccati'")
