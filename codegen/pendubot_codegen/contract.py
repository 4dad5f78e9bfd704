"""design.json: the Design written as a documented, hashed contract.

Sorted keys, floats written by repr (they round-trip exactly), matrices as lists
of rows, and `hash`: the SHA-256 of the canonical JSON of everything else. The
C library carries the same hash; the ctypes binding compares the two.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math

import numpy as np

from .design import Design, design_arrays

SCHEMA_VERSION = 1


def _plain(v):
    if isinstance(v, np.ndarray):
        if v.dtype.kind == "c":
            raise TypeError("complex arrays are not part of the contract")
        return _plain(v.tolist())
    if isinstance(v, (list, tuple)):
        return [_plain(e) for e in v]
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (int, np.integer)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        if not math.isfinite(f):
            raise ValueError(f"non-finite number {f!r} in the design")
        return f
    if isinstance(v, dict):
        return {k: _plain(e) for k, e in v.items()}
    return v


def config_dict(cfg) -> dict:
    d = dataclasses.asdict(cfg)
    d.pop("source", None)
    return _plain(d)


def design_dict(d: Design) -> dict:
    """Everything in design.json but the hash."""
    out = {k: _plain(v) for k, v in design_arrays(d).items()}
    out["config"] = config_dict(d.config)
    out["eig_Phi"] = {"re": _plain(np.linalg.eigvals(d.Phi).real),
                      "im": _plain(np.linalg.eigvals(d.Phi).imag)}
    out["terminal_modes"] = [{"eigenvalue_re": m.eigenvalue.real, "eigenvalue_im": m.eigenvalue.imag,
                              "rows": list(m.rows), "sides": m.sides} for m in d.terminal_modes]
    out["sizes"] = {"n": d.n, "N": d.N, "n_rows": d.n_rows,
                    "rows": {k: [s.start, s.stop] for k, s in d.row_kinds.items()}}
    out["schema_version"] = SCHEMA_VERSION
    out["sign_convention"] = ("u = K x with x the deviation from x_ref (angles wrapped), "
                              "K = -(B'PB + r)^-1 B'PA; Phi = A_mpc + B_mpc K")
    return out


def canonical(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)


def content_hash(obj: dict) -> str:
    return hashlib.sha256(canonical(obj).encode()).hexdigest()


def design_json(d: Design) -> str:
    """The text of design.json (deterministic for a given design)."""
    body = design_dict(d)
    body["hash"] = content_hash(body)
    return json.dumps(body, sort_keys=True, indent=1, allow_nan=False) + "\n"


def read_design_json(path) -> dict:
    """Load design.json and check its hash (a hand-edited file is refused)."""
    with open(path, encoding="utf-8") as fh:
        body = json.load(fh)
    h = body.pop("hash", None)
    if h != content_hash(body):
        raise ValueError(f"{path}: content hash does not match; regenerate it")
    body["hash"] = h
    return body
