"""The angle step's estimator (runtime_c/pdb_estimator.c) of a built libpdb on its own,
through ctypes: for controllers that are not the library's own (the NMPC's routes,
nmpc/route_controller.py; benchmarks/dfki_nmpc.py), fed the torque they applied."""
from __future__ import annotations

import ctypes as C

import numpy as np

_DP = C.POINTER(C.c_double)


class EstState(C.Structure):
    """pdb_est_t (runtime_c/pdb_estimator.h), field for field."""
    _fields_ = [("seen", C.c_int), ("gap", C.c_int), ("missing", C.c_int), ("filtering", C.c_int),
                ("q_prev", C.c_double * 2), ("rate", C.c_double * 2), ("xd", C.c_double * 4),
                ("x", C.c_double * 4), ("d", C.c_double), ("coulomb", C.c_double),
                ("P", C.c_double * 25),
                ("x_hat", C.c_double * 4), ("u_hist", C.c_double * 4), ("u_head", C.c_int)]


class CEstimator:
    """pdb_est_* of a built libpdb (pendubot build): reset, measure, after_step, and the
    EKF's or the MHE's torque-disturbance estimate d (0 for the other kinds)."""

    def __init__(self, lib_path):
        self.lib = C.CDLL(str(lib_path))
        self.lib.pdb_est_reset.argtypes = [C.c_void_p]
        self.lib.pdb_est_measure.argtypes = [C.c_void_p, _DP, C.c_double, _DP]
        self.lib.pdb_est_after_step.argtypes = [C.c_void_p, C.c_double, C.c_int, C.c_double]
        self.lib.pdb_est_size.restype = C.c_size_t
        self.lib.pdb_est_kind.restype = C.c_int
        size, base = self.lib.pdb_est_size(), C.sizeof(EstState)
        self.kind = self.lib.pdb_est_kind()
        # kind 3 (the MHE): pdb_est_t is EstState's fields, then the MHE's window, which the
        # binding holds as bytes and does not read; the other kinds: EstState exactly
        if not (size == base if self.kind != 3 else size > base):
            raise RuntimeError(f"{lib_path}: pdb_est_t is {size} bytes (estimator kind "
                               f"{self.kind}), the binding's layout {base}")
        self._mem = (C.c_double * ((size + 7) // 8))()   # 8-byte aligned, as pdb_est_t
        self.st = EstState.from_buffer(self._mem)
        self.buf = C.cast(self._mem, C.c_void_p)
        self.x = np.zeros(4)

    @property
    def d(self) -> float:
        return float(self.st.d)

    @property
    def coulomb(self) -> float:
        """The arm's Coulomb friction the EKF's model steps with (PDB_EST_COULOMB; 0 after
        reset): the library's controller hands its estimate over, a caller of this binding
        sets it before measure()."""
        return float(self.st.coulomb)

    @coulomb.setter
    def coulomb(self, c: float) -> None:
        self.st.coulomb = float(c)

    def reset(self) -> None:
        self.lib.pdb_est_reset(self.buf)

    def measure(self, q, u_prev: float) -> np.ndarray:
        q = np.ascontiguousarray(q, float)
        self.lib.pdb_est_measure(self.buf, q.ctypes.data_as(_DP), float(u_prev),
                                 self.x.ctypes.data_as(_DP))
        return self.x.copy()

    def after_step(self, u: float, u_prev: float, mode: int = 0) -> None:
        """mode: the linear MPC's (0 swing-up, 1 balancing; the kf filters in 1 only)."""
        self.lib.pdb_est_after_step(self.buf, float(u), int(mode), float(u_prev))
