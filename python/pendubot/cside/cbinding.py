"""ctypes binding of the generated C library (libpdb.so built by `pendubot build`).

The workspace is an opaque buffer of pdb_ws_size() bytes, so Python never mirrors
the struct. The library must carry the design hash of the design.json it is used
with; otherwise it is refused (regenerate or rebuild).
"""
from __future__ import annotations

import ctypes as ct
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pendubot_codegen.config import ConfigError

from pendubot.reference.controller import StepResult
from pendubot.reference.mpc import Fallback, Status

_D = ct.POINTER(ct.c_double)


class _Info(ct.Structure):
    _fields_ = [("mode", ct.c_int), ("status", ct.c_int), ("iterations", ct.c_int),
                ("shortcut", ct.c_int), ("fallback", ct.c_int), ("rejected", ct.c_int)]


class StaleLibraryError(ConfigError, RuntimeError):
    """The library was built from another design than the design.json given (bad input:
    the CLI exits 2; still a RuntimeError for callers that caught it as one)."""


_LOADED: dict[str, ct.CDLL] = {}


def load_library(path) -> ct.CDLL:
    """Load libpdb once per path and declare every symbol's types."""
    path = str(Path(path).resolve())
    if path in _LOADED:
        return _LOADED[path]
    if not Path(path).is_file():
        raise FileNotFoundError(f"{path}: no such library (run `pendubot build`)")
    lib = ct.CDLL(path)
    lib.pdb_init.argtypes = [ct.c_void_p]
    lib.pdb_init.restype = ct.c_int
    lib.pdb_reset.argtypes = [ct.c_void_p]
    lib.pdb_reset.restype = ct.c_int
    lib.pdb_step.argtypes = [ct.c_void_p, _D, _D, ct.POINTER(_Info)]
    lib.pdb_step_angles.argtypes = [ct.c_void_p, _D, _D, ct.POINTER(_Info)]
    lib.pdb_step_angles.restype = ct.c_int
    lib.pdb_estimate.argtypes = [ct.c_void_p]
    lib.pdb_estimate.restype = _D
    lib.pdb_step.restype = ct.c_int
    lib.pdb_set_history.argtypes = [ct.c_void_p, ct.c_int, ct.c_double, ct.c_double]
    lib.pdb_set_history.restype = ct.c_int
    lib.pdb_perturbations.argtypes = [ct.c_void_p]
    lib.pdb_perturbations.restype = _D
    lib.pdb_set_max_iter.argtypes = [ct.c_int]
    lib.pdb_set_max_iter.restype = ct.c_int
    lib.pdb_status_str.argtypes = [ct.c_int]
    lib.pdb_status_str.restype = ct.c_char_p
    lib.pdb_ws_size.argtypes = []
    lib.pdb_ws_size.restype = ct.c_size_t
    lib.pdb_n_perturbations.argtypes = []
    lib.pdb_n_perturbations.restype = ct.c_int
    lib.pdb_plan_rung.argtypes = [ct.c_void_p]
    lib.pdb_plan_rung.restype = ct.c_int
    lib.pdb_design_hash.argtypes = []
    lib.pdb_design_hash.restype = ct.c_char_p
    for name in ("pdb_f", "pdb_rk4", "pdb_jac", "pdb_energy_total", "pdb_energy_pendulum"):
        fn = getattr(lib, name)
        fn.argtypes = [ct.POINTER(_D), ct.POINTER(_D), ct.POINTER(ct.c_int), _D, ct.c_int]
        fn.restype = ct.c_int
    _LOADED[path] = lib
    return lib


def _vec(a, n: int, name: str) -> np.ndarray:
    v = np.ascontiguousarray(a, dtype=float).reshape(-1)
    if v.shape != (n,):
        raise ValueError(f"{name} has shape {np.shape(a)}, expected ({n},)")
    return v


def _ptr(v: np.ndarray):
    return v.ctypes.data_as(_D)


@dataclass
class CStepResult(StepResult):
    message: str = ""


class CController:
    """The generated C controller with the Python controller's interface."""

    def __init__(self, lib_path, design_hash: str | None = None, generated=None):
        """design_hash: the one the library must carry; with `generated` (the folder it was
        built from), that folder is checked first (its manifest and design.json) and its
        design.json's hash is the one required."""
        if generated is not None:
            from pendubot_codegen.contract import check_generated
            h = check_generated(generated)["hash"]
            if design_hash is not None and design_hash != h:
                raise StaleLibraryError(f"{generated}: holds design {h[:12]}..., not the "
                                        f"{design_hash[:12]}... asked for")
            design_hash = h
        if design_hash is None:
            raise ValueError("CController needs design_hash or generated")
        self.lib = load_library(lib_path)
        got = self.lib.pdb_design_hash().decode()
        if got != design_hash:
            raise StaleLibraryError(
                f"{lib_path} was built for design {got[:12]}..., but design.json is "
                f"{design_hash[:12]}...: regenerate (pendubot generate) and rebuild (pendubot build)")
        self.ws = ct.create_string_buffer(int(self.lib.pdb_ws_size()))
        self.n_f = int(self.lib.pdb_n_perturbations())
        self._y = np.zeros(4)
        self._q = np.zeros(2)
        self._u = ct.c_double(0.0)
        self._info = _Info()
        st = self.lib.pdb_init(self.ws)
        if st != 0:
            raise RuntimeError(f"pdb_init: {self.lib.pdb_status_str(st).decode()}")

    def reset(self) -> None:
        self.lib.pdb_reset(self.ws)

    def set_history(self, mode: int, u_prev: float, eps: float = 0.0) -> None:
        """Bumpless transfer: continue from a known mode, last torque and integrator."""
        if self.lib.pdb_set_history(self.ws, int(mode), float(u_prev), float(eps)) != 0:
            raise ValueError(f"set_history(mode = {mode!r}, u_prev = {u_prev!r}, eps = {eps!r}): "
                             "mode must be 0 or 1, u_prev finite and within the torque bounds, "
                             "eps finite")

    def perturbations(self) -> np.ndarray:
        """The perturbation sequence f behind the last balancing torque (a copy)."""
        p = self.lib.pdb_perturbations(self.ws)
        return np.ctypeslib.as_array(p, shape=(self.n_f,)).copy()

    @property
    def plan_rung(self) -> int:
        """The plan the next planned swing-up tracks (pdb_plan_rung): its rung in
        Design.plan_rungs, the main plan's at Design.plan_start."""
        return int(self.lib.pdb_plan_rung(self.ws))

    def set_max_iter(self, n: int) -> None:
        if self.lib.pdb_set_max_iter(int(n)) != 0:
            raise ValueError(f"max_iter = {n!r}: must be >= 1")

    def step(self, x) -> CStepResult:
        self._y[:] = _vec(x, 4, "measured state x")
        return self._result(self.lib.pdb_step(self.ws, _ptr(self._y), ct.byref(self._u),
                                              ct.byref(self._info)))

    def step_angles(self, q) -> CStepResult:
        """The step from the two measured angles (pdb_step_angles)."""
        self._q[:] = _vec(q, 2, "measured angles q")
        return self._result(self.lib.pdb_step_angles(self.ws, _ptr(self._q), ct.byref(self._u),
                                                     ct.byref(self._info)))

    def estimate(self) -> np.ndarray:
        """The state the last angle step handed to the controller (a copy)."""
        return np.ctypeslib.as_array(self.lib.pdb_estimate(self.ws), shape=(4,)).copy()

    def _result(self, st: int) -> CStepResult:
        if st == 6:
            raise ValueError("pdb_step: NULL argument")
        i = self._info
        return CStepResult(self._u.value, i.mode, Status(st), i.iterations, bool(i.shortcut),
                           Fallback(i.fallback), rejected=i.rejected,
                           message=self.lib.pdb_status_str(st).decode())


class CModel:
    """The generated CasADi model functions from C: f, Jacobians, RK4 step, energies.

    Work arrays are sized from each function's own *_work() query, as a C caller
    sizes them from the PDB_<FN>_SZ_* defines."""

    _NAMES = ("pdb_f", "pdb_jac", "pdb_rk4", "pdb_energy_total", "pdb_energy_pendulum")

    def __init__(self, lib_path):
        self.lib = load_library(lib_path)
        self._work = {}
        for name in self._NAMES:
            work = getattr(self.lib, name + "_work")
            work.argtypes = [ct.POINTER(ct.c_int)] * 4
            work.restype = ct.c_int
            sz = [ct.c_int(0) for _ in range(4)]
            if work(*[ct.byref(v) for v in sz]) != 0:
                raise RuntimeError(f"{name}_work failed")
            n_arg, n_res, n_iw, n_w = (v.value for v in sz)
            self._work[name] = ((_D * max(n_arg, 1))(), (_D * max(n_res, 1))(),
                                (ct.c_int * max(n_iw, 1))(), np.zeros(max(n_w, 1)))

    def _call(self, name, inputs, out_sizes):
        args, res, iw, w = self._work[name]
        keep = [np.ascontiguousarray(v, float) for v in inputs]
        outs = [np.zeros(n) for n in out_sizes]
        for k, v in enumerate(keep):
            args[k] = _ptr(v)
        for k, v in enumerate(outs):
            res[k] = _ptr(v)
        if getattr(self.lib, name)(args, res, iw, _ptr(w), 0) != 0:
            raise RuntimeError(f"generated model function {name} failed")
        return outs

    @staticmethod
    def _u(u) -> np.ndarray:
        if not math.isfinite(float(u)):
            raise ValueError(f"u = {u!r}: must be finite")
        return np.array([float(u)])

    def f(self, x, u: float) -> np.ndarray:
        """dx/dt, eqs. (4)-(5)."""
        return self._call("pdb_f", [_vec(x, 4, "x"), self._u(u)], [4])[0]

    def jac(self, x, u: float) -> tuple[np.ndarray, np.ndarray]:
        """(df/dx as 4x4, df/du as 4)."""
        a, b = self._call("pdb_jac", [_vec(x, 4, "x"), self._u(u)], [16, 4])
        return a.reshape(4, 4), b

    def rk4(self, x, u: float, h: float) -> np.ndarray:
        if not (math.isfinite(h) and h > 0):
            raise ValueError(f"h = {h!r}: must be a finite step > 0")
        return self._call("pdb_rk4", [_vec(x, 4, "x"), self._u(u), np.array([float(h)])], [4])[0]

    def energy_total(self, x) -> float:
        return float(self._call("pdb_energy_total", [_vec(x, 4, "x")], [1])[0][0])

    def energy_pendulum(self, x) -> float:
        return float(self._call("pdb_energy_pendulum", [_vec(x, 4, "x")], [1])[0][0])
