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
from pathlib import Path

import numpy as np

from .config import MHE_KEYS, ConfigError, Estimator, Nmpc, Plan
from .design import Design, design_arrays
from .estimator import coulomb_model, coulomb_width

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


# Sections added to the Config after schema version 1, written only when they differ
# from their defaults: a design of the defaults keeps its bytes and its hash (its task
# is then the default one, task.DEFAULT; x_ref is written either way).
_WRITTEN_WHEN_SET = ("task", "controller", "nmpc")
#: the design's alternate plans (Design.ladder_*), written only when there are any
LADDER_FIELDS = ("ladder_len", "ladder_x", "ladder_u", "ladder_K")


def config_dict(cfg) -> dict:
    d = dataclasses.asdict(cfg)
    d.pop("source", None)
    defaults = {f.name: f.default_factory() for f in dataclasses.fields(cfg)
                if f.name in _WRITTEN_WHEN_SET}
    for name, default in defaults.items():
        # the NMPC's table is its generated C's input: named by the hash whenever it is the
        # controller, defaults or not (a default changed in the code is then another design)
        if name == "nmpc" and cfg.controller.kind == "nmpc":
            continue
        if getattr(cfg, name) == default:
            d.pop(name)
    for key in MHE_KEYS:   # the MHE's keys (kind "mhe" only) when set: other designs keep their hash
        if getattr(cfg.estimator, key) == getattr(Estimator, key):
            d["estimator"].pop(key)
    # keys added after designs were committed: written when set, so those keep their hash
    for key in ("velocity_weight", "du_weight", "arm_rate_weight", "climb_margin"):
        if getattr(cfg.swingup.plan, key) == getattr(Plan, key):
            d["swingup"]["plan"].pop(key)
    if coulomb_width(cfg) == 0:   # where it does not act (0, another kind, no friction to model)
        d["estimator"].pop("coulomb_width")
    if coulomb_model(cfg) != "stick":   # added later: written where it acts, so others keep their hash
        d["estimator"].pop("coulomb_model")
    if "nmpc" in d:   # keys added later, written when set, so NMPC designs keep their hash
        for key in ("lost_Q", "lost_R", "guess_rate", "feedback", "qp_lam_scale",
                    "sqp_iterations"):
            if getattr(cfg.nmpc, key) == getattr(Nmpc, key):
                d["nmpc"].pop(key)
        over = cfg.nmpc.estimator.as_dict()   # [nmpc.estimator]: as the TOML has it
        if over:   # each key as [estimator]'s is written
            est = dataclasses.asdict(dataclasses.replace(cfg.estimator, **over))
            d["nmpc"]["estimator"] = {k: est[k] for k in over}
        else:
            d["nmpc"].pop("estimator")
    if cfg.swingup.plan.alternates == Plan.alternates:
        d["swingup"]["plan"].pop("alternates")
    else:   # as the TOML has it: a list of tables
        d["swingup"]["plan"]["alternates"] = d["swingup"]["plan"]["alternates"]["rungs"]
    return _plain(d)


def task_dict(d: Design) -> dict:
    """The equilibrium by name and what the runtime needs of it (export's PDB_PEND_*)."""
    return {"equilibrium": d.equilibrium, "pendulum_ref": d.pendulum_ref,
            "pendulum_up": d.pendulum_up}


def design_dict(d: Design) -> dict:
    """Everything in design.json but the hash."""
    out = {k: _plain(v) for k, v in design_arrays(d).items()}
    if d.ladder_len.size == 0:   # no alternate plans: a design of before them keeps its hash
        for k in LADDER_FIELDS:
            out.pop(k)
    out["config"] = config_dict(d.config)
    out["eig_Phi"] = {"re": _plain(np.linalg.eigvals(d.Phi).real),
                      "im": _plain(np.linalg.eigvals(d.Phi).imag)}
    out["terminal_modes"] = [{"eigenvalue_re": m.eigenvalue.real, "eigenvalue_im": m.eigenvalue.imag,
                              "rows": list(m.rows), "sides": m.sides} for m in d.terminal_modes]
    out["sizes"] = {"n": d.n, "N": d.N, "n_rows": d.n_rows,
                    "rows": {k: [s.start, s.stop] for k, s in d.row_kinds.items()}}
    if "task" in out["config"]:     # the task's derived numbers, beside x_ref (task.py)
        out["task"] = task_dict(d)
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


class GeneratedFolderError(ConfigError):
    """A generated folder is damaged or was changed after `pendubot generate` (exit 2)."""


MANIFEST = "MANIFEST.sha256"


def read_design_json(path) -> dict:
    """Load design.json and check its hash, recomputed over its content (a hand-edited
    file is refused, its hash field kept or not); a damaged file is one line."""
    try:
        text = open(path, encoding="utf-8").read()
    except OSError as exc:
        raise GeneratedFolderError(f"{path}: cannot read it ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise GeneratedFolderError(f"{path}: damaged (not UTF-8 text); regenerate it "
                                   "(pendubot generate)") from None
    try:
        body = json.loads(text)
    except ValueError as exc:
        raise GeneratedFolderError(f"{path}: damaged, not valid JSON ({exc}); regenerate it "
                                   "(pendubot generate)") from None
    if not isinstance(body, dict):
        raise GeneratedFolderError(f"{path}: damaged (not a JSON object); regenerate it")
    h = body.pop("hash", None)
    try:
        ok = h == content_hash(body)
    except ValueError:
        ok = False
    if not ok:
        raise GeneratedFolderError(f"{path}: tampered with: content hash does not match (its "
                                   f"content does not give its hash {str(h)[:12]}...); "
                                   "regenerate it (pendubot generate)")
    body["hash"] = h
    return body


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _folder_files(folder: Path) -> list[str]:
    """Every file under folder (posix relative paths, sorted), the manifest and hidden
    files (a leading dot) left out."""
    out = []
    for p in folder.rglob("*"):
        rel = p.relative_to(folder)
        if p.is_file() and rel.as_posix() != MANIFEST and not any(
                part.startswith(".") for part in rel.parts):
            out.append(rel.as_posix())
    return sorted(out)


def manifest_text(folder) -> str:
    """sha256sum's format ("<hex>  <path>"), one line per file, sorted, no timestamps:
    `sha256sum -c MANIFEST.sha256` in the folder checks it too."""
    folder = Path(folder)
    return "".join(f"{_digest(folder / f)}  {f}\n" for f in _folder_files(folder))


def write_manifest(folder) -> Path:
    folder = Path(folder)
    path = folder / MANIFEST
    path.write_text(manifest_text(folder), encoding="utf-8")
    return path


def check_generated(folder) -> dict:
    """The checks of a generated folder before it is built or used: the manifest's digest
    of every file, and design.json's hash over its content. Returns design.json's body;
    raises GeneratedFolderError naming the file that is missing, extra, changed or damaged."""
    folder = Path(folder)
    man = folder / MANIFEST
    if not man.is_file():
        raise GeneratedFolderError(f"{man}: missing, so the folder cannot be checked; "
                                   f"regenerate it (pendubot generate --out {folder})")
    want = {}
    for n, line in enumerate(man.read_text(encoding="utf-8", errors="replace").splitlines(), 1):
        digest, sep, name = line.partition("  ")
        if not sep or len(digest) != 64 or not name:
            raise GeneratedFolderError(f"{man}: damaged at line {n}; regenerate the folder")
        want[name] = digest
    have = _folder_files(folder)
    for name in sorted(want):
        if not (folder / name).is_file():
            raise GeneratedFolderError(f"{folder / name}: missing (listed in {MANIFEST}); "
                                       "regenerate the folder")
        if _digest(folder / name) != want[name]:
            raise GeneratedFolderError(f"{folder / name}: tampered with: changed since "
                                       f"`pendubot generate` (its SHA-256 is not the one in "
                                       f"{MANIFEST}); regenerate the folder")
    extra = [f for f in have if f not in want]
    if extra:
        raise GeneratedFolderError(f"{folder / extra[0]}: not written by `pendubot generate` "
                                   f"(not in {MANIFEST}); remove it or regenerate the folder")
    return read_design_json(folder / "design.json")
