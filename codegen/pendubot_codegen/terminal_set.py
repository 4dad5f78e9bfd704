"""The low-complexity terminal set P0(W, alpha_lo, alpha_hi) of eq. (23), sized by LP.

W is built from the left eigenvectors of Phi: z = y x evolves as z+ = lambda z.
A real eigenvalue gives one row; a complex pair gives its real rows (Re y, Im y),
on whose plane Phi acts as a rotation by arg(lambda) scaled by |lambda|. A box on
that plane is invariant only when |Re lambda| + |Im lambda| <= 1; otherwise the
pair gets a symmetric polygon of 2m sides (m rows), the fewest that the
rotation-and-scaling maps into itself. The set is symmetric (alpha_lo = -alpha_hi)
and each mode (real, or pair) has one scale alpha_g.

Admissibility of the set under u = K x (shifted bounds of eq. 25, u_ref = 0):
    u_min <= K x <= u_max,  du_min <= K (Phi - I) x <= du_max  for all x in P0;
with invariance this holds along the whole mode-2 tail. In the modal coordinates
zeta = W_m x the support of c'x over the set is linear in the scales alpha_g,
so the sizing is an LP (scipy's HiGHS).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linprog


class TerminalSetError(RuntimeError):
    """No invariant low-complexity set could be built (Phi not Schur, or too lightly damped)."""


@dataclass(frozen=True)
class Mode:
    eigenvalue: complex
    rows: tuple[int, ...]   # rows of W belonging to this mode
    sides: int              # 2 for a real mode (an interval), 2m for a pair's polygon


@dataclass(frozen=True)
class TerminalSet:
    W: np.ndarray          # n_W x n
    alpha_lo: np.ndarray   # n_W
    alpha_hi: np.ndarray   # n_W
    modes: tuple[Mode, ...]
    scale: float           # the common scale rho of stage 1 (see size_terminal_set)


def _normalize_left(y: np.ndarray) -> np.ndarray:
    """Fix the arbitrary complex scale of an eigenvector deterministically."""
    idx = int(np.argmax(np.abs(y) - 1e-9 * np.arange(len(y))))  # first of near-ties
    y = y / (y[idx] / abs(y[idx]))
    return y / np.linalg.norm(y)


def polygon_sides_for(lam: complex, max_sides: int) -> int:
    """Fewest sides 2m >= 4 of a regular symmetric polygon that lam (as a rotation and
    scaling of the plane) maps into itself; raise if max_sides is not enough."""
    rho, omega = abs(lam), np.angle(lam)
    for sides in range(4, max_sides + 1, 2):
        normals = np.array([[np.cos(np.pi * j * 2 / sides), np.sin(np.pi * j * 2 / sides)]
                            for j in range(sides)])
        # vertices of the polygon {v: |n_j v| <= 1}, at the bisectors of adjacent normals
        ang = np.pi * (2 * np.arange(sides) + 1) / sides
        verts = np.column_stack([np.cos(ang), np.sin(ang)]) / np.cos(np.pi / sides)
        R = rho * np.array([[np.cos(omega), -np.sin(omega)], [np.sin(omega), np.cos(omega)]])
        if (normals @ R @ verts.T).max() <= 1.0 - 1e-12:
            return sides
    raise TerminalSetError(
        f"eigenvalue {lam:.6g} of Phi (|lambda| = {rho:.9f}) needs more than {max_sides} "
        "polygon sides for an invariant set: raise mpc.terminal_set.polygon_sides_max")


def build_W(Phi: np.ndarray, max_sides: int) -> tuple[np.ndarray, np.ndarray, tuple[Mode, ...]]:
    """Rows W of the set and the square modal matrix W_m (one or two rows per mode)."""
    lam, Y = np.linalg.eig(Phi.T)      # columns: left eigenvectors of Phi
    if np.abs(lam).max() >= 1.0:
        raise TerminalSetError(f"Phi is not Schur stable (spectral radius {np.abs(lam).max():.6g})")
    order = sorted(range(len(lam)), key=lambda i: (round(float(abs(lam[i])), 12), -lam[i].imag))
    modal_rows, rows, modes = [], [], []
    done = set()
    for i in order:
        if i in done:
            continue
        if abs(lam[i].imag) < 1e-12 * max(1.0, abs(lam[i])):
            y = _normalize_left(Y[:, i].real.astype(complex)).real
            modal_rows.append(y)
            modes.append(Mode(complex(lam[i].real), (len(rows),), 2))
            rows.append(y)
            done.add(i)
            continue
        # take the member of the pair with positive imaginary part; skip its conjugate
        j = min((k for k in range(len(lam)) if k not in done and k != i),
                key=lambda k: abs(lam[k] - np.conj(lam[i])))
        done.update((i, j))
        if lam[i].imag < 0:
            i = j
        y = _normalize_left(Y[:, i])
        re, im = y.real, y.imag
        modal_rows += [re, im]
        a, b = lam[i].real, lam[i].imag
        sides = 4 if abs(a) + abs(b) <= 1.0 - 1e-12 else polygon_sides_for(lam[i], max_sides)
        first = len(rows)
        for jj in range(sides // 2):
            t = np.pi * jj * 2 / sides
            rows.append(np.cos(t) * re + np.sin(t) * im)
        modes.append(Mode(complex(lam[i]), tuple(range(first, len(rows))), sides))
    return np.array(rows), np.array(modal_rows), tuple(modes)


def _support_coeffs(c: np.ndarray, V: np.ndarray, modes: tuple[Mode, ...]) -> np.ndarray:
    """h[g] such that max over the set of c'x = sum_g alpha_g h[g]."""
    cz = c @ V           # the functional in modal coordinates
    h = np.zeros(len(modes))
    k = 0
    for g, mode in enumerate(modes):
        if mode.sides == 2:
            h[g] = abs(cz[k])
            k += 1
        else:
            p, q = cz[k], cz[k + 1]
            s = mode.sides
            ang = np.pi * (2 * np.arange(s) + 1) / s
            verts = np.column_stack([np.cos(ang), np.sin(ang)]) / np.cos(np.pi / s)
            h[g] = float(np.max(verts @ np.array([p, q])))
            k += 2
    return h


def size_terminal_set(Phi, K, P, u_min, u_max, du_min, du_max, method: str = "ellipsoid",
                      max_sides: int = 64) -> TerminalSet:
    """The admissible invariant set of eq. (23) with its scales from two LPs.

    Stage 1 (both methods) maximizes a common scale rho: "ellipsoid" puts each face
    at rho * sqrt(w P^{-1} w') so that the level set x'Px <= rho^2 of the LQ cost
    fits inside; "uniform" puts every face (unit-norm rows) at rho. Stage 2 keeps
    that and pushes each mode's faces out as far as admissibility allows
    (maximizing the sum of the relative scales), so the set only grows.
    """
    W, Wm, modes = build_W(Phi, max_sides)
    V = np.linalg.inv(Wm)
    n = Phi.shape[0]
    k = K.reshape(n)
    funcs = [(k, min(u_max, -u_min)), (k @ (Phi - np.eye(n)), min(du_max, -du_min))]
    A_ub = np.array([_support_coeffs(c, V, modes) for c, _ in funcs])
    b_ub = np.array([b for _, b in funcs])
    Pinv = np.linalg.inv(P)
    if method == "ellipsoid":
        sigma = np.array([max(np.sqrt(W[r] @ Pinv @ W[r]) for r in m.rows) for m in modes])
    elif method == "uniform":
        sigma = np.ones(len(modes))
    else:
        raise ValueError(f"terminal set method {method!r}: must be 'ellipsoid' or 'uniform'")
    # stage 1: max rho s.t. A_ub (rho sigma) <= b
    res1 = linprog(c=[-1.0], A_ub=(A_ub @ sigma).reshape(-1, 1), b_ub=b_ub,
                   bounds=[(0, None)], method="highs")
    if res1.status != 0:
        raise TerminalSetError(f"terminal set LP (stage 1) failed: {res1.message}")
    if not res1.x[0] > 0:
        raise TerminalSetError(f"terminal set LP (stage 1): the largest common scale is "
                               f"{res1.x[0]:.3g}, not > 0 (the bounds leave no room)")
    rho = float(res1.x[0])
    # stage 2: alpha_g >= rho sigma_g (kept a hair inside so stage 2 stays feasible)
    lo = rho * sigma * (1 - 1e-9)
    res2 = linprog(c=-1.0 / sigma, A_ub=A_ub, b_ub=b_ub,
                   bounds=[(l, None) for l in lo], method="highs")
    if res2.status != 0:
        raise TerminalSetError(f"terminal set LP (stage 2) failed: {res2.message}")
    alpha_g = res2.x
    # HiGHS meets the constraints to its tolerance; shrink by that so admissibility is strict
    slack = (A_ub @ alpha_g) / b_ub
    alpha_g = alpha_g / max(1.0, float(slack.max())) * (1 - 1e-9)
    alpha_hi = np.zeros(len(W))
    for g, m in enumerate(modes):
        alpha_hi[list(m.rows)] = alpha_g[g]
    return TerminalSet(W=W, alpha_lo=-alpha_hi, alpha_hi=alpha_hi, modes=modes, scale=rho)
