"""The excitation experiment as C data for pendubot_target (`pendubot excite --emit-c DIR`).

    emit(cfg, spec, DIR)   -> DIR/pdb_excite_data.c and DIR/excitation.json
    load(DIR, cfg)         -> the checked experiment folder (ExcitationData)

pdb_excite_data.c holds the signal s_k (excitation.signal) as a const array of
C99 hexadecimal floating constants, which give back the same doubles, and its
safety data (torque and rate bounds, PD gains, the box) as a pdb_exc_data_t
(runtime_c/target/pdb_excite.h). Its id is the SHA-256 of that content; the target
prints it in its log. excitation.json holds the specification, the id and the
SHA-256 of the C file, so a changed or damaged file is refused by name.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pendubot_codegen.config import Config, ConfigError

from .excitation import ExcitationSpec, signal

C_FILE, JSON_FILE = "pdb_excite_data.c", "excitation.json"
FORMAT = 1
MAX_SAMPLES = 360000 - 200 - 1      # the target's buffer (one hour at 100 Hz) less the ramp


@dataclass(frozen=True)
class ExcitationData:
    """An experiment folder, checked: what the target plays."""
    folder: Path
    id: str
    spec: ExcitationSpec
    T: float
    K: int
    bounds: dict            # u_min, u_max, du_min, du_max
    config: str             # the configuration it was made from


def _fields(cfg: Config, spec: ExcitationSpec) -> list[tuple[str, float]]:
    m = cfg.mpc
    return [("T", m.T), ("u_min", m.u_min), ("u_max", m.u_max), ("du_min", m.du_min),
            ("du_max", m.du_max), ("kp", spec.kp), ("kd", spec.kd), ("q1_ref", spec.q1_ref),
            ("box_q1", spec.box_q1), ("box_dq1", spec.box_dq1), ("box_dq2", spec.box_dq2)]


def content_id(s: np.ndarray, fields, kind: str) -> str:
    """SHA-256 over the kind, the named numbers and the signal's bytes (little endian)."""
    h = hashlib.sha256(f"pdb-excite-{FORMAT}:{kind}:".encode())
    for name, v in fields:
        h.update(f"{name}={float(v).hex()};".encode())
    h.update(np.asarray(s, "<f8").tobytes())
    return h.hexdigest()


def c_text(s: np.ndarray, fields, kind: str, ident: str, header: str) -> str:
    vals = [float(v).hex() for v in s]
    rows = ["    " + ", ".join(vals[i:i + 6]) + "," for i in range(0, len(vals), 6)]
    f = dict(fields)
    return "\n".join([
        "/*",
        f" * {C_FILE}: an excitation experiment for pendubot_target (runtime_c/target/pdb_excite.h),",
        " * written by `pendubot excite --emit-c`. Do not edit: `pendubot target run --excite` checks",
        f" * its digest ({JSON_FILE}). {header}",
        " * u_k = rate_limit(sat(s_k - kp (q1m_k - q1_ref) - kd dq1m_k)); a stop outside the box.",
        " */",
        '#include "pdb_excite.h"',
        "",
        f"static const double signal_[{len(vals)}] = {{",
        *rows,
        "};",
        "",
        "const pdb_exc_data_t pdb_exc_data = {",
        f'    "{ident}", "{kind}", {len(vals)}L, signal_,',
        "    " + ", ".join(f"{float(f[k]).hex()} /* {k} */" for k in
                           ("T", "u_min", "u_max", "du_min", "du_max")) + ",",
        "    " + ", ".join(f"{float(f[k]).hex()} /* {k} */" for k in
                           ("kp", "kd", "q1_ref", "box_q1", "box_dq1", "box_dq2")),
        "};",
        ""])


def emit(cfg: Config, spec: ExcitationSpec, folder: Path) -> dict:
    """Write the experiment `spec` for configuration `cfg` into `folder`; its summary."""
    spec.check()
    s = signal(spec, cfg)
    if not 1 <= len(s) <= MAX_SAMPLES:
        raise ConfigError(f"--duration = {spec.duration!r}: {len(s)} samples; the target holds "
                          f"1 to {MAX_SAMPLES} (with the ramp back to 0)")
    if not np.all(np.isfinite(s)):
        raise ConfigError("the excitation signal is not finite")   # pragma: no cover (checked spec)
    fields = _fields(cfg, spec)
    ident = content_id(s, fields, spec.kind)
    header = (f"Configuration: {Path(cfg.source).name}; {spec.kind}, {len(s)} samples at "
              f"T = {cfg.mpc.T:g} s, seed {spec.seed}.")
    text = c_text(s, fields, spec.kind, ident, header)
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise ConfigError(f"--emit-c = {str(folder)!r}: is a file, not a folder")
    folder.mkdir(parents=True, exist_ok=True)
    (folder / C_FILE).write_text(text, encoding="utf-8")
    meta = {"format": FORMAT, "id": ident, "c_sha256": hashlib.sha256(text.encode()).hexdigest(),
            "config": cfg.source, "spec": dataclasses.asdict(spec), "K": len(s),
            **{k: v for k, v in fields}, "max_abs_s": float(np.abs(s).max())}
    (folder / JSON_FILE).write_text(json.dumps(meta, indent=2) + "\n", encoding="utf-8")
    return meta


def load(folder, cfg: Config) -> ExcitationData:
    """The experiment folder `folder`, checked against itself and against cfg (its T and
    bounds): a one-line ConfigError names what does not fit."""
    folder = Path(folder)
    name = f"--excite = {str(folder)!r}"
    if not (folder / JSON_FILE).is_file() or not (folder / C_FILE).is_file():
        raise ConfigError(f"{name}: not an experiment folder (no {JSON_FILE} and {C_FILE}: "
                          "write one with pendubot excite --emit-c DIR)")
    try:
        meta = json.loads((folder / JSON_FILE).read_text(encoding="utf-8"))
        spec = ExcitationSpec(**meta["spec"])
        fmt, ident, digest, K = meta["format"], meta["id"], meta["c_sha256"], int(meta["K"])
    except (ValueError, KeyError, TypeError):
        raise ConfigError(f"{name}: {JSON_FILE} is damaged (not the JSON pendubot excite writes)") from None
    if fmt != FORMAT:
        raise ConfigError(f"{name}: format {fmt!r}, this tool reads {FORMAT}")
    text = (folder / C_FILE).read_bytes()
    if hashlib.sha256(text).hexdigest() != digest:
        raise ConfigError(f"{name}: {C_FILE} changed since pendubot excite wrote it (its SHA-256 is "
                          f"not {JSON_FILE}'s): write it again")
    fields = _fields(cfg, spec)
    for key, v in fields:
        if not (isinstance(meta.get(key), (int, float)) and math.isclose(meta[key], v, rel_tol=1e-12, abs_tol=0)):
            raise ConfigError(f"{name}: made with {key} = {meta.get(key)!r}, but {Path(cfg.source).name} "
                              f"has {v!r}: emit it again with this --config")
    if content_id(signal(spec, cfg), fields, spec.kind) != ident:
        raise ConfigError(f"{name}: its id is not its content's (damaged): write it again")
    return ExcitationData(folder, ident, spec, cfg.mpc.T, K,
                          {k: v for k, v in fields if k.startswith(("u_", "du_"))}, meta["config"])
