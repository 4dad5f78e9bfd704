"""`pendubot import dfki FILE --out F.toml`: their parameter file as a full configuration of
ours, written from configs/top.toml's text (its comments kept) with [plant] from the
file, [task] up-up and the torque bounds from the torque limit."""
from __future__ import annotations

import textwrap
from pathlib import Path

from pendubot_codegen.config import ConfigError, config_from_dict, tomllib
from pendubot_codegen.config_text import set_keys

from . import dfki

#: the configuration the import starts from: up-up with a plan, in a checkout
BASE = Path(__file__).resolve().parents[3] / "configs" / "top.toml"
PLANT_NOTES = {
    "m1": "link 1 mass (their m1)", "l1": "link 1 length (their l1)",
    "lc1": "link 1: shoulder to centre of mass (their r1)",
    "I1": "link 1 inertia about its centroid (their I1 - m1 r1^2)",
    "b1": "link 1 viscous friction, N m s (their b1)",
    "m2": "link 2 mass (their m2)", "l2": "link 2 length (their l2)",
    "lc2": "link 2: elbow to centre of mass (their r2)",
    "I2": "link 2 inertia about its centroid (their I2 - m2 r2^2)",
    "b2": "link 2 viscous friction, N m s (their b2)", "g": "their g",
}


def _drop_list(text: str | None) -> tuple:
    return tuple(s.strip() for s in text.split(",") if s.strip()) if text else ()


def import_text(base_text: str, params: dict, source: str, torque_limit: float,
                drop=()) -> str:
    """The configuration's text (pure): base_text with the plant, task and torque bounds set."""
    if not torque_limit > 0:
        raise ConfigError(f"--torque-limit = {torque_limit!r}: must be > 0 (N m)")
    plant = dfki.plant_values(params, drop)
    dropped = ", ".join(f"{k} = {params[k]!r}" for d in drop
                        for k in ((d,) if d == "Ir" else (d + "1", d + "2")) if k in params)
    why = ("our model has no Coulomb friction and no motor inertia; the RealAIGym leaderboards "
           "simulate their plant with b, cf and Ir all 0, which --drop b,cf,Ir reproduces"
           if drop else "")
    header = [f"# Imported by `pendubot import dfki` from {source}",
              "# (DFKI's double pendulum, dfki-ric-underactuated-lab/double_pendulum: their I about",
              "# the joint axes moved to the centroids, I - m r^2; lc = r)."]
    header += ["# " + ln for ln in textwrap.wrap(
        f"Dropped (set to 0): {dropped or 'nothing'}" + (f" ({why})." if why else "."), 88)]
    header += [f"# Torque bound +-{torque_limit!r} N m on the shoulder; the elbow is unactuated.",
               "# The rest is configs/top.toml's (up-up with a planned swing-up)."]
    lines = base_text.splitlines()
    while lines and lines[0].startswith("#"):   # the base's own header describes the base
        lines.pop(0)
    text = "\n".join(header + lines) + "\n"
    text = text.replace("# Table 1. g is not given in the paper.\n",
                        "# From the DFKI parameter file (see the header).\n")
    for k, v in plant.items():
        text = set_keys(text, "plant", {k: v}, note=PLANT_NOTES[k])
    text = set_keys(text, "task", {"equilibrium": "up-up"})
    text = set_keys(text, "mpc", {"u_min": -float(torque_limit), "u_max": float(torque_limit)},
                    note="torque bounds: the imported torque limit")
    return text


def cmd_import_dfki(args) -> int:
    base = Path(args.base) if args.base else BASE
    try:
        base_text = base.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(f"--base = {str(base)!r}: cannot read it ({exc.strerror})") from None
    params = dfki.read_parameters(args.file)
    limit = args.torque_limit if args.torque_limit is not None else params.get("tl1")
    if limit is None:
        raise ConfigError(f"{args.file}: no tl1 in the file: give --torque-limit")
    text = import_text(base_text, params, args.file, float(limit), _drop_list(args.drop))
    # the text must load as a configuration before it is written: a bad import leaves no file
    config_from_dict(tomllib.loads(text), source=str(args.out))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    print(f"wrote       {out}   (plant from {args.file}, torque bound +-{float(limit)!r} N m, "
          f"dropped: {args.drop or 'nothing'})")
    return 0
