"""The generated C NMPC (runtime_c/pdb_nmpc.c, pdb_riccati.c; docs/nmpc_c.md) through ctypes:
build it from an (Ocp, Reference), then `CNmpc` (reset / prepare / feedback / step, the guess)
and `c_qp_solve` (the C Riccati IPM on a python/pendubot/nmpc/qp.OcpQp).

The build compiles with cc directly (no CMake target): -std=c99 -Wall -Wextra -Werror
-pedantic (the CasADi file with -Wno-unused-parameter, as the project's pdb_model), optionally
with -fsanitize=address,undefined.
"""
from __future__ import annotations

import ctypes as C
import os
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[3]
RUNTIME = REPO / "runtime_c"
STRICT = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]
SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer",
            "-g"]
SOURCES = ["pdb_nmpc.c", "pdb_riccati.c"]


def generate(ocp, ref, out: Path, P=None) -> dict:
    from pendubot_codegen.nmpc_export import export_nmpc
    return export_nmpc(ocp, ref, out, P=P)


def _cc(cmd: list) -> None:
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(" ".join(cmd) + "\n" + r.stderr)


def build(gen_dir: Path, out: Path | None = None, opt: str = "-O2", sanitize: bool = False,
          extra_sources: tuple = (), extra_flags: tuple = ()) -> Path:
    """Compile the generated files in gen_dir with the runtime into a shared library."""
    gen_dir = Path(gen_dir)
    out = Path(out) if out else gen_dir / ("libpdb_nmpc_san.so" if sanitize else "libpdb_nmpc.so")
    flags = STRICT + opt.split() + ["-fPIC", f"-I{gen_dir}", f"-I{RUNTIME}"] + list(extra_flags)
    if sanitize:
        flags += SANITIZE
    objs = []
    srcs = [(RUNTIME / s, []) for s in SOURCES] + [(gen_dir / "pdb_nmpc_data.c", []),
                                                   (gen_dir / "pdb_nmpc_model.c", ["-Wno-unused-parameter"])]
    srcs += [(Path(s), []) for s in extra_sources]
    for src, more in srcs:
        obj = out.parent / (src.stem + ("_san" if sanitize else "") + ".o")
        _cc(["cc", *flags, *more, "-c", str(src), "-o", str(obj)])
        objs.append(str(obj))
    _cc(["cc", "-shared", *(SANITIZE if sanitize else []), "-o", str(out), *objs, "-lm"])
    return out


def _structs(nmax: int, mmax: int, nz: int):
    D = C.c_double

    class Qp(C.Structure):
        _fields_ = [("N", C.c_int), ("m", C.c_int * (nmax + 1)),
                    ("Q", D * (nz * nz) * (nmax + 1)), ("q", D * nz * (nmax + 1)),
                    ("R", D * nmax), ("S", D * nz * nmax), ("r", D * nmax),
                    ("A", D * (nz * nz) * nmax), ("B", D * nz * nmax), ("b", D * nz * nmax),
                    ("Gz", D * (mmax * nz) * (nmax + 1)), ("Gv", D * mmax * (nmax + 1)),
                    ("h", D * mmax * (nmax + 1))]

    class Sol(C.Structure):
        _fields_ = [("z", D * nz * (nmax + 1)), ("v", D * (nmax + 1)), ("pi", D * nz * (nmax + 1)),
                    ("lam", D * mmax * (nmax + 1)), ("t", D * mmax * (nmax + 1)),
                    ("iterations", C.c_int), ("status", C.c_int)]

    class Info(C.Structure):
        _fields_ = [("status", C.c_int), ("qp_status", C.c_int), ("qp_iterations", C.c_int)]

    class Ref(C.Structure):
        _fields_ = [("x", D * 4), ("u", D)]

    return Qp, Sol, Info, Ref


def _np(field) -> np.ndarray:
    return np.ctypeslib.as_array(field)


@dataclass(frozen=True)
class CStep:
    u: float
    status: int
    qp_status: int
    qp_iterations: int


class CNmpcLib:
    """The loaded library; sizes read from it (checked against the ctypes layouts)."""

    def __init__(self, path: Path, nmax: int, mmax: int, nz: int = 5):
        self.lib = C.CDLL(str(path))
        L = self.lib
        self.nmax, self.mmax, self.nz = nmax, mmax, nz
        self.Qp, self.Sol, self.Info, self.Ref = _structs(nmax, mmax, nz)
        for name in ("pdb_ocp_qp_size", "pdb_ocp_qp_sol_size", "pdb_ocp_qp_work_size", "pdb_nmpc_ws_size"):
            getattr(L, name).restype = C.c_size_t
        assert L.pdb_ocp_qp_size() == C.sizeof(self.Qp), "pdb_ocp_qp_t layout"
        assert L.pdb_ocp_qp_sol_size() == C.sizeof(self.Sol), "pdb_ocp_qp_sol_t layout"
        assert L.pdb_nmpc_horizon() == nmax
        for name in ("pdb_ocp_qp_solve", "pdb_ocp_qp_resolve"):
            getattr(L, name).argtypes = [C.POINTER(self.Qp), C.POINTER(C.c_double), C.c_double,
                                         C.c_double, C.c_int, C.c_void_p, C.POINTER(self.Sol)]
        for name in ("pdb_nmpc_guess_z", "pdb_nmpc_guess_v"):
            getattr(L, name).restype = C.POINTER(C.c_double)
            getattr(L, name).argtypes = [C.c_void_p]
        L.pdb_nmpc_qp_solution.restype = C.POINTER(self.Sol)
        L.pdb_nmpc_qp_solution.argtypes = [C.c_void_p]
        L.pdb_nmpc_qp.restype = C.POINTER(self.Qp)
        L.pdb_nmpc_qp.argtypes = [C.c_void_p]
        L.pdb_nmpc_init.argtypes = [C.c_void_p]
        L.pdb_nmpc_reset.argtypes = [C.c_void_p, C.POINTER(C.c_double), C.c_double, C.POINTER(self.Ref)]
        L.pdb_nmpc_prepare.argtypes = [C.c_void_p]
        for name in ("pdb_nmpc_feedback", "pdb_nmpc_step"):
            getattr(L, name).argtypes = [C.c_void_p, C.POINTER(C.c_double), C.POINTER(self.Ref),
                                         C.POINTER(C.c_double), C.POINTER(self.Info)]
        L.pdb_nmpc_set_terminal.argtypes = [C.c_void_p, C.POINTER(C.c_double)]
        L.pdb_nmpc_set_weights.argtypes = [C.c_void_p, C.POINTER(C.c_double), C.c_double]
        L.pdb_nmpc_sqp_steps.argtypes = [C.c_void_p]
        L.pdb_nmpc_sqp_steps.restype = C.c_int
        L.pdb_nmpc_status_str.restype = C.c_char_p
        self._work = C.create_string_buffer(L.pdb_ocp_qp_work_size())

    # --- the QP ------------------------------------------------------------------------
    def qp_struct(self, qp):
        """A python OcpQp (nz = 5, nv = 1) as a pdb_ocp_qp_t."""
        s = self.Qp()
        N = qp.N
        assert N <= self.nmax and qp.nz == self.nz and qp.nv == 1
        s.N = N
        for k in range(N + 1):
            m = len(qp.h[k])
            assert m <= self.mmax
            s.m[k] = m
            _np(s.Q[k])[:] = np.asarray(qp.Q[k], float).reshape(-1)
            _np(s.q[k])[:] = np.asarray(qp.q[k], float).reshape(-1)
            if m:
                _np(s.Gz[k])[:m * self.nz] = np.asarray(qp.Gz[k], float).reshape(-1)
                _np(s.h[k])[:m] = np.asarray(qp.h[k], float)
                if k < N:
                    _np(s.Gv[k])[:m] = np.asarray(qp.Gv[k], float).reshape(-1)
            if k < N:
                s.R[k] = float(np.asarray(qp.R[k]).reshape(-1)[0])
                _np(s.S[k])[:] = np.asarray(qp.S[k], float).reshape(-1)
                s.r[k] = float(np.asarray(qp.r[k]).reshape(-1)[0])
                _np(s.A[k])[:] = np.asarray(qp.A[k], float).reshape(-1)
                _np(s.B[k])[:] = np.asarray(qp.B[k], float).reshape(-1)
                _np(s.b[k])[:] = np.asarray(qp.b[k], float).reshape(-1)
        return s

    def solution(self, sol, N: int, m: list) -> dict:
        return {"z": _np(sol.z)[:N + 1].copy(), "v": _np(sol.v)[:N].reshape(N, 1).copy(),
                "pi": _np(sol.pi)[:N + 1].copy(),
                "lam": [_np(sol.lam)[k, :m[k]].copy() for k in range(N + 1)],
                "iterations": int(sol.iterations), "status": int(sol.status)}

    def qp_solve(self, qp, z0, tol=1e-10, res_tol=1e-9, max_iter=50, resolve: bool = False) -> dict:
        """pdb_ocp_qp_solve (resolve: pdb_ocp_qp_resolve, reusing the analysis of the last solve with
        this library's work: the caller's promise that only z0, A, B, b, q, r, h, Q_N changed)."""
        s = self.qp_struct(qp)
        sol = self.Sol()
        z0 = np.ascontiguousarray(z0, float)
        fn = self.lib.pdb_ocp_qp_resolve if resolve else self.lib.pdb_ocp_qp_solve
        fn(C.byref(s), z0.ctypes.data_as(C.POINTER(C.c_double)), tol, res_tol, max_iter,
           C.cast(self._work, C.c_void_p), C.byref(sol))
        return self.solution(sol, qp.N, [len(h) for h in qp.h])


class CNmpc:
    """One workspace of the C RTI (the interface of nmpc.rti.Rti where it makes sense)."""

    def __init__(self, lib: CNmpcLib):
        self.L = lib
        self.ws = C.create_string_buffer(lib.lib.pdb_nmpc_ws_size())
        self.p = C.cast(self.ws, C.c_void_p)
        st = lib.lib.pdb_nmpc_init(self.p)
        if st != 0:   # (not an assert: python -O would skip the initialisation itself)
            raise RuntimeError(f"pdb_nmpc_init: status {st} (the library's model and data files "
                               "not generated together?)")
        self.info = lib.Info()

    def _ref(self, ref):
        if ref is None:
            return None
        r = self.L.Ref()
        _np(r.x)[:] = np.asarray(ref.x, float)
        r.u = float(ref.u)
        return C.byref(r)

    def reset(self, x, u_prev: float = 0.0, ref=None) -> int:
        x = np.ascontiguousarray(x, float)
        return self.L.lib.pdb_nmpc_reset(self.p, x.ctypes.data_as(C.POINTER(C.c_double)),
                                         float(u_prev), self._ref(ref))

    def init(self) -> int:
        """pdb_nmpc_init again: the folder's constants, no guess."""
        return self.L.lib.pdb_nmpc_init(self.p)

    def prepare(self) -> int:
        return self.L.lib.pdb_nmpc_prepare(self.p)

    def set_feedback(self, kind: str) -> int:
        """pdb_nmpc_set_feedback: "qp" or "tangent" (another name: the C's refusal, 5)."""
        return self.L.lib.pdb_nmpc_set_feedback(self.p, {"qp": 0, "tangent": 1}.get(kind, -1))

    def set_terminal(self, P) -> int:
        P = np.ascontiguousarray(P, float).reshape(-1)
        return self.L.lib.pdb_nmpc_set_terminal(self.p, P.ctypes.data_as(C.POINTER(C.c_double)))

    def set_weights(self, Q, R: float) -> int:
        Q = np.ascontiguousarray(Q, float).reshape(-1)
        return self.L.lib.pdb_nmpc_set_weights(self.p, Q.ctypes.data_as(C.POINTER(C.c_double)),
                                               C.c_double(float(R)))

    def feedback(self, x, ref=None, prepare: bool = False) -> CStep:
        x = np.ascontiguousarray(x, float)
        u = C.c_double(np.nan)
        fn = self.L.lib.pdb_nmpc_step if prepare else self.L.lib.pdb_nmpc_feedback
        st = fn(self.p, x.ctypes.data_as(C.POINTER(C.c_double)), self._ref(ref), C.byref(u),
                C.byref(self.info))
        return CStep(u.value, st, self.info.qp_status, self.info.qp_iterations)

    def step(self, x, ref=None) -> CStep:
        return self.feedback(x, ref, prepare=True)

    @property
    def Zb(self) -> np.ndarray:
        n = self.L.nmax
        return np.ctypeslib.as_array(self.L.lib.pdb_nmpc_guess_z(self.p), (n + 1, 5)).copy()

    @property
    def Vb(self) -> np.ndarray:
        n = self.L.nmax
        return np.ctypeslib.as_array(self.L.lib.pdb_nmpc_guess_v(self.p), (n,)).copy()

    @property
    def plan_u(self) -> np.ndarray:
        return self.Zb[:-1, 4] + self.Vb

    @property
    def sqp_steps(self) -> int:
        """pdb_nmpc_sqp_steps: the linearizations of the last preparation."""
        return int(self.L.lib.pdb_nmpc_sqp_steps(self.p))


def build_for(ocp, ref, out: Path, sanitize: bool = False, opt: str = "-O2", P=None,
              extra_sources: tuple = (), extra_flags: tuple = ()) -> tuple[CNmpcLib, Path]:
    """Generate for (ocp, ref) into out, build, load."""
    from pendubot_codegen.nmpc_export import rows_per_stage
    out = Path(out)
    generate(ocp, ref, out, P=P)
    lib = build(out, opt=opt, sanitize=sanitize, extra_sources=extra_sources,
                extra_flags=extra_flags)
    mmax = max(max(rows_per_stage(ocp)), 1)
    if sanitize:
        return None, lib          # load it in a process with the sanitizer's runtime preloaded
    return CNmpcLib(lib, ocp.N, mmax), lib


def load_generated(ocp, generated: Path, build_dir: Path, opt: str = "-O2") -> CNmpcLib:
    """The NMPC of a generated folder (controller.kind = "nmpc": its pdb_nmpc_* files),
    built into build_dir (the folder itself is left as generated) and loaded; ocp: the
    configuration's, whose N and rows the library's layouts are checked against."""
    from pendubot_codegen.nmpc_export import rows_per_stage
    generated, build_dir = Path(generated), Path(build_dir)
    if not (generated / "pdb_nmpc_data.h").is_file():
        from pendubot_codegen.config import ConfigError
        raise ConfigError(f"--generated = {str(generated)!r}: no pdb_nmpc_data.h there (generated "
                          'from a configuration whose controller.kind is not "nmpc"?)')
    build_dir.mkdir(parents=True, exist_ok=True)
    lib = build(generated, out=build_dir / "libpdb_nmpc.so", opt=opt)
    return CNmpcLib(lib, ocp.N, max(max(rows_per_stage(ocp)), 1))


def sanitizer_env() -> dict:
    """The environment to load a -fsanitize=address build into a non-instrumented python."""
    asan = subprocess.run(["cc", "-print-file-name=libasan.so"], capture_output=True, text=True,
                          check=True).stdout.strip()
    ubsan = subprocess.run(["cc", "-print-file-name=libubsan.so"], capture_output=True, text=True,
                           check=True).stdout.strip()
    env = dict(os.environ)
    env["LD_PRELOAD"] = f"{asan} {ubsan}"
    env["ASAN_OPTIONS"] = "detect_leaks=0:abort_on_error=1"
    env["UBSAN_OPTIONS"] = "halt_on_error=1:print_stacktrace=1"
    return env
