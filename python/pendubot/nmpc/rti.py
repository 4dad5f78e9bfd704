"""The SQP real-time iteration (Diehl's RTI) on the augmented multiple-shooting OCP.

Each sample, one Gauss-Newton SQP step around the guess (Zb, Vb) (z_k = (x_k, u_{k-1}),
v_k = u_k - u_{k-1}; dynamics.py):

  preparation (before the state is measured): shift the last solution one sample (the new
  last interval holds the torque), linearize Fa at every stage (A_k, B_k, the defect
  b_k = Fa(Zb_k, Vb_k) - Zb_{k+1}), and build the QP of `build_qp` in the deltas;
  feedback (once x(t) arrives): dz_0 = (x(t), u applied last) - Zb_0, solve that QP, take
  the full step Zb += dz, Vb += dv and apply u_0 = u_{-1} + Vb_0.

With ocp.feedback = "tangent" (the advanced step, Zavala and Biegler's asNMPC on the RTI) the
QP is solved in the preparation instead, for the z_0 the model predicts from the last
measurement under the torque applied; the feedback then moves that solution to first order
in dz_0 = z_0 measured - predicted along the QP's sensitivity (dv_k = K_k dz_k with the IPM's
last Riccati gains, whose barrier weights keep an active bound active), the torque clipped
to the rate and torque bounds: no QP on the measurement. When that step leaves a row by more
than 1e-6 (1 + |h|) (the active set changed, or the QP is infeasible at the measurement) the
QP is solved for the measured z_0 instead, as is a QP changed after its preparation (weights,
reference). runtime_c/pdb_nmpc.c does the same.

The stage cost is linear least squares, so Gauss-Newton's Hessian is its exact Hessian
(2 Q, 2 R); the model's second derivatives are left out. If the QP fails the torque is the
previous plan's (the shifted guess's u_0, within the bounds) and the status says so.
"""
from __future__ import annotations

import dataclasses
import math

import time
from dataclasses import dataclass

import numpy as np

from . import condensed, riccati_ipm
from .dynamics import NV, NX, NZ, StageFunctions, stage_functions, terminal_weight
from .problem import Ocp, Reference
from .qp import OcpQp, two_sided_rows


@dataclass(frozen=True)
class RtiStep:
    """What a feedback phase gives: the torque, the QP's outcome and the two phases' times
    (prep_s: the preparation that built this QP, after the previous feedback)."""
    u: float
    qp_status: int
    qp_iterations: int
    prep_s: float
    feedback_s: float


def stage_cost(ocp: Ocp, P: np.ndarray):
    """The Gauss-Newton (here exact) Hessian blocks of the cost in (z, v), 1/2 convention:
    stage 2 diag(Q, R) on z, S = 2 R e_5', R_v = 2 R (u = z[4] + v); terminal 2 diag(P, 0)."""
    Qk = np.zeros((NZ, NZ))
    Qk[:NX, :NX] = 2 * ocp.Q
    Qk[NX, NX] = 2 * ocp.R
    S = np.zeros((NV, NZ))
    S[0, NX] = 2 * ocp.R
    R = np.full((NV, NV), 2 * ocp.R)
    QN = np.zeros((NZ, NZ))
    QN[:NX, :NX] = 2 * P
    return Qk, S, R, QN


def build_qp(ocp: Ocp, fns: StageFunctions, ref: Reference, P: np.ndarray,
             Zb: np.ndarray, Vb: np.ndarray) -> OcpQp:
    """The QP of one SQP step at the guess Zb (N+1 x 5), Vb (N x 1): qp.OcpQp in the deltas.

    Gradients 2 Q (x - x_r), 2 R (u - u_r) at the guess; rows u_min <= u <= u_max and
    du_min <= v <= du_max for k < N, x_min <= x_k <= x_max for k >= 1 (finite sides)."""
    N = ocp.N
    Fa, A, B = fns.stages(Zb[:N].T, Vb.T)
    Fa, A, B = np.array(Fa), np.array(A), np.array(B)
    Qk, S, R, QN = stage_cost(ocp, P)
    ub = Zb[:N, NX] + Vb[:, 0]                  # the guess's torques u_k
    Qs, qs, Rs, Ss, rs, As, Bs, bs, Gzs, Gvs, hs = ([] for _ in range(11))
    e_u = np.zeros((1, NZ))
    e_u[0, NX] = 1.0
    box = np.hstack([np.eye(NX), np.zeros((NX, 1))])
    has_box = bool(np.any(np.isfinite(ocp.x_min)) or np.any(np.isfinite(ocp.x_max)))
    for k in range(N + 1):
        xk = Zb[k, :NX]
        if k < N:
            Qs.append(Qk)
            qs.append(np.concatenate([2 * ocp.Q @ (xk - ref.x), [2 * ocp.R * (ub[k] - ref.u)]]))
            Rs.append(R)
            Ss.append(S)
            rs.append(np.array([2 * ocp.R * (ub[k] - ref.u)]))
            As.append(A[:, k * NZ:(k + 1) * NZ])
            Bs.append(B[:, k:k + 1])
            bs.append(Fa[:, k] - Zb[k + 1])
            Cz = [e_u, np.zeros((1, NZ))]
            Cv = [np.ones((1, NV)), np.ones((1, NV))]
            tk = plan_margin(ocp, k)
            lo = [ocp.u_min + tk - ub[k], ocp.du_min - Vb[k, 0]]
            hi = [ocp.u_max - tk - ub[k], ocp.du_max - Vb[k, 0]]
        else:
            Qs.append(QN)
            qs.append(np.concatenate([2 * P @ (xk - ref.x), [0.0]]))
            Cz, Cv, lo, hi = [], [], [], []
        if k >= 1 and has_box:
            Cz.append(box)
            Cv.append(np.zeros((NX, NV)))
            lo.extend(ocp.x_min - xk)
            hi.extend(ocp.x_max - xk)
        if Cz:
            Gz, Gv, h = two_sided_rows(np.vstack(Cz), np.vstack(Cv), np.array(lo, float),
                                       np.array(hi, float))
        else:
            Gz, Gv, h = np.zeros((0, NZ)), np.zeros((0, NV)), np.zeros(0)
        Gzs.append(Gz)
        Gvs.append(Gv)
        hs.append(h)
    return OcpQp(Qs, qs, Rs, Ss, rs, As, Bs, bs, Gzs, Gvs, hs)


def plan_margin(ocp: Ocp, k: int) -> float:
    """The torque margin of stage k (pdb_nmpc.c's tighten): u_tighten ramped in at the slower
    rate bound a stage, min(u_tighten, k min(-du_min, du_max)), so a torque at a bound at stage
    0 can always reach the tightened bounds (a margin above twice the rate bound would
    otherwise make the QP infeasible with u_prev at a bound)."""
    return min(ocp.u_tighten, k * min(-ocp.du_min, ocp.du_max))


class Rti:
    """The RTI controller: reset(x, u_prev) once, then step(x, u_prev) each sample."""

    def __init__(self, ocp: Ocp, ref: Reference, fns: StageFunctions | None = None):
        K = ocp.sqp_iterations   # (the configuration checks its own; an override here too)
        if isinstance(K, bool) or not isinstance(K, (int, np.integer)) or K < 1:
            raise ValueError(f"sqp_iterations = {K!r}: must be a whole number of QPs a sample, "
                             "at least 1")
        self.ocp = ocp
        self.fns = fns or stage_functions(ocp)
        self._P_cache: dict = {}
        self.set_reference(ref)
        self.Zb = self.Vb = self.qp = None
        self.prep_s = 0.0
        self.adv = None        # tangent: the QP's solution for the predicted z_0 (dz_0 = 0)
        self.sqp_steps = 0     # the linearizations of the last preparation (pdb_nmpc_sqp_steps)
        self._z_meas = None    # tangent: (x measured, u applied) of the last feedback, predicted from

    def set_weights(self, Q, R: float, P=None) -> None:
        """Other stage weights from the next preparation on (pdb_nmpc_set_weights), and the
        terminal weight with them: P, or the DARE's for them at the reference."""
        Q = np.asarray(Q, float)
        if (Q.shape != (NX, NX) or not np.all(np.isfinite(Q)) or not np.array_equal(Q, Q.T)
                or np.linalg.eigvalsh(Q).min() < -1e-12 * (1.0 + np.abs(Q).max())
                or not (math.isfinite(R) and R > 0)):   # as pdb_nmpc_set_weights refuses
            raise ValueError(f"set_weights: Q = {Q.tolist()}, R = {R!r}: Q must be a symmetric "
                             "positive semi-definite 4 x 4 and R > 0")
        self.ocp = dataclasses.replace(self.ocp, Q=Q, R=float(R))
        self.adv = None
        if P is not None:
            self.P = np.asarray(P, float)
        else:
            self.set_reference(self.ref)

    def set_reference(self, ref: Reference) -> None:
        """Track `ref` from the next preparation on (its terminal weight computed once)."""
        key = (tuple(np.asarray(ref.x, float)), float(ref.u),
               tuple(np.asarray(self.ocp.Q, float).ravel()), float(self.ocp.R))
        if key not in self._P_cache:
            self._P_cache[key] = terminal_weight(self.ocp, self.fns, ref)
        self.ref, self.P = ref, self._P_cache[key]
        self.adv = None

    def reset(self, x, u_prev: float = 0.0) -> None:
        """A cold guess (every stage at x, the torque held at u_prev), prepared."""
        z = np.append(np.asarray(x, float), u_prev)
        self.Zb = np.tile(z, (self.ocp.N + 1, 1))
        self.Vb = np.zeros((self.ocp.N, NV))
        self._z_meas = None
        self.prepare()

    def prepare(self) -> float:
        """Linearize around the current guess and build the QP (tangent: z_0 predicted first,
        the QP solved after); with ocp.sqp_iterations = K > 1, K - 1 full Gauss-Newton steps
        at z_0 first (the QP solved for dz_0 = 0, its step taken, linearized again; a QP that
        fails ends them), so the feedback's QP is the K-th. Returns its time (s)."""
        t0 = time.perf_counter()
        if self._z_meas is not None:   # tangent: z_0 the model's image of the last measurement
            x, u = self._z_meas
            self.Zb[0, :NX] = np.array(self.fns.F(x, u)).reshape(NX)
            self.Zb[0, NX] = u
            self._z_meas = None
        self.rebuild()
        self.sqp_steps = 1
        for _ in range(self.ocp.sqp_iterations - 1):   # full steps at z_0 first (pdb_nmpc.c)
            sol = self.solve_qp(np.zeros(NZ))
            if sol.status not in (0, 1) or not (np.all(np.isfinite(sol.v))
                                                and np.all(np.isfinite(sol.z))):
                self.adv = sol   # this QP's for dz_0 = 0: the tangent's, not solved again
                break
            self.Zb = self.Zb + sol.z
            self.Vb = self.Vb + sol.v
            self.rebuild()
            self.sqp_steps += 1
        if self.ocp.feedback != "tangent":
            self.adv = None
        elif self.adv is None:
            self.adv = self.solve_qp(np.zeros(NZ))
        self.prep_s = time.perf_counter() - t0
        return self.prep_s

    def rebuild(self) -> None:
        """The QP built at the current guess (prepare's, after its prediction and after each
        extra step). Alone: the prepared QP for new weights or a new reference at the same
        guess, as pdb_nmpc_set_weights, set_terminal and a new ref at the feedback rebuild the
        C's Hessians and gradients (no prediction, no extra Gauss-Newton steps); the tangent's
        QP then solved at the next feedback."""
        self.qp = build_qp(self.ocp, self.fns, self.ref, self.P, self.Zb, self.Vb)
        self.adv = None

    def shift(self) -> None:
        """The guess one sample on; the new last interval holds the last torque (v = 0)."""
        last = np.array(self.fns.stage(self.Zb[-1], 0.0)[0]).reshape(NZ)
        self.Zb = np.vstack([self.Zb[1:], last])
        self.Vb = np.vstack([self.Vb[1:], np.zeros((1, NV))])

    def solve_qp(self, dz0):
        o = self.ocp
        if o.qp_solver == "daqp":
            return condensed.solve(self.qp, dz0)
        return riccati_ipm.solve(self.qp, dz0, tol=o.qp_tol, max_iter=o.qp_max_iter,
                                 lam_scale=o.qp_lam_scale)

    def feedback(self, x, u_prev: float) -> RtiStep:
        """Insert the measured state, solve the prepared QP, update the guess, give u_0."""
        t0 = time.perf_counter()
        z0 = np.append(np.asarray(x, float), u_prev)
        if not np.all(np.isfinite(z0)):   # pdb_nmpc's PDB_NMPC_ERR_NONFINITE: no QP, the guess kept
            u = float(u_prev + self.Vb[0, 0])
            u = min(max(u, u_prev + self.ocp.du_min), u_prev + self.ocp.du_max)
            u = min(max(u if math.isfinite(u) else u_prev, self.ocp.u_min), self.ocp.u_max)
            self._z_meas = None
            return RtiStep(u, -1, 0, self.prep_s, time.perf_counter() - t0)
        dz0 = z0 - self.Zb[0]
        tangent = False
        if self.ocp.feedback == "tangent":
            if self.adv is None:   # the QP changed after its preparation
                self.adv = self.solve_qp(np.zeros(NZ))
            sol = self.adv
            if sol.status not in (0, 1):
                tangent = True     # failed at the prediction: its status and the fallback
            elif sol.K is not None and np.all(np.isfinite(sol.v)):   # the last factorization's gains
                dz, dv = self._tangent(sol, dz0)
                tangent = self._keeps_rows(sol, dz, dv)   # else the active set changed
        if not tangent:
            sol = self.solve_qp(dz0)
        if sol.status in (0, 1) and np.all(np.isfinite(sol.v)):
            if tangent:   # added as pdb_nmpc.c's apply_tangent adds
                self.Zb = self.Zb + (sol.z + dz)
                self.Vb = self.Vb + (sol.v + dv)
            else:
                self.Zb = self.Zb + sol.z
                self.Vb = self.Vb + sol.v
            self.Zb[0] = z0
            u = float(u_prev + self.Vb[0, 0])
            if tangent:   # first order in dz_0: the QP's rate bounds are not kept by it
                u = min(max(u, u_prev + self.ocp.du_min), u_prev + self.ocp.du_max)
        else:   # keep the previous plan's torque, within the torque and rate bounds
            self.Zb[0] = z0
            u = float(self.Zb[0, NX] + self.Vb[0, 0])
            u = min(max(u, u_prev + self.ocp.du_min), u_prev + self.ocp.du_max)
        u = min(max(u, self.ocp.u_min), self.ocp.u_max)
        if self.ocp.feedback == "tangent":
            self._z_meas = (z0[:NX].copy(), u)   # the measurement and the torque applied on it
        return RtiStep(u, sol.status, sol.iterations, self.prep_s, time.perf_counter() - t0)

    def _tangent(self, sol, dz0):
        """The solution's first-order change for dz_0: dv_k = K_k dz_k,
        dz_{k+1} = A_k dz_k + B_k dv_k (pdb_nmpc.c's apply_tangent)."""
        N = self.ocp.N
        dz, dv = np.zeros((N + 1, NZ)), np.zeros((N, NV))
        d = dz0.copy()
        for k in range(N):
            e = sol.K[k] @ d
            dz[k], dv[k] = d, e
            d = self.qp.A[k] @ d + self.qp.B[k] @ e
        dz[N] = d
        return dz, dv

    def _keeps_rows(self, sol, dz, dv) -> bool:
        """Whether the advanced solution plus the first-order change keeps every stage's rows
        within 1e-6 (1 + |h|) (pdb_nmpc.c's tangent_step)."""
        qp, N = self.qp, self.ocp.N
        for k in range(N + 1):
            if not len(qp.h[k]):
                continue
            r = qp.Gz[k] @ (sol.z[k] + dz[k])
            if k < N:
                r = r + qp.Gv[k] @ (sol.v[k] + dv[k])
            if np.any(r - qp.h[k] > 1e-6 * (1.0 + np.abs(qp.h[k]))):
                return False
        return True

    @property
    def plan_x(self) -> np.ndarray:
        """The predicted states x_0..x_N of the current guess (after a feedback: the plan)."""
        return self.Zb[:, :NX].copy()

    @property
    def plan_u(self) -> np.ndarray:
        """The predicted torques u_0..u_{N-1} of the current guess."""
        return self.Zb[:-1, NX] + self.Vb[:, 0]

    def step(self, x, u_prev: float) -> RtiStep:
        """One sample: feedback, then shift and prepare the next QP (timed for the next)."""
        out = self.feedback(x, u_prev)
        t0 = time.perf_counter()
        self.shift()
        self.prepare()
        self.prep_s = time.perf_counter() - t0
        return out

    def iterate(self, x, u_prev: float) -> RtiStep:
        """A full SQP step on a fixed state (no shift): feedback, then re-linearize there.
        Repeated, this is Gauss-Newton SQP converging to the NLP's solution."""
        out = self.feedback(x, u_prev)
        self._z_meas = None   # the same state again: nothing to predict
        self.prepare()
        return out
