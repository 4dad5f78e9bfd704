"""What the commands' glue shares: the design of --config, the checks of a number option
and of a seed, a generated folder's hash check, its library and its C controller, the NMPC
commands' --route / --dwell, and the gap table verify prints.

Each error is a ConfigError one-liner naming the bad value (pendubot exits 2).
"""
from __future__ import annotations

import math
from pathlib import Path

from pendubot_codegen.config import ConfigError, load_config


def load_design(args):
    from pendubot_codegen.design import make_design
    cfg = load_config(args.config)
    return cfg, make_design(cfg)


def check_number(option: str, v: float, lo: float, hi: float, unit: str) -> None:
    if not (math.isfinite(v) and lo <= v <= hi):
        raise ConfigError(f"{option} = {v!r}: must be finite, from {lo:g} to {hi:g} {unit}")


def check_seed(v: int) -> None:
    if not 0 <= v < 2**32:
        raise ConfigError(f"--seed = {v!r}: must be 0 to 2**32 - 1")


def generated_lib(d, generated: Path, sanitize: bool = False):
    """(shared library, design hash) of `generated`, built if needed; refused when
    the folder was generated from another design than d."""
    from pendubot.cside.build import build
    have = generated_hash(d, generated)
    return build(generated, sanitize=sanitize), have


def nmpc_estimator_lib(cfg, lib, generated: Path):
    """The library whose estimator the NMPC runs on: `lib` (the linear MPC's, built from
    `generated`), or with [nmpc.estimator] the one of generated/nmpc_estimator (that
    estimator's own generated folder, written by `pendubot generate`), built if needed."""
    from pendubot_codegen.config import NMPC_ESTIMATOR_DIR, nmpc_estimator_config
    from pendubot_codegen.design import make_design
    est_cfg = nmpc_estimator_config(cfg)
    if est_cfg is None:
        return lib
    folder = Path(generated) / NMPC_ESTIMATOR_DIR
    if not (folder / "design.json").is_file():
        raise ConfigError(f"--generated = {str(generated)!r}: no {NMPC_ESTIMATOR_DIR}/ there, which "
                          "[nmpc.estimator] needs: regenerate it (pendubot generate --config ... "
                          f"--out {generated})")
    return generated_lib(make_design(est_cfg), folder)[0]


def generated_hash(d, generated: Path) -> str:
    """The design hash of `generated`; refused (ConfigError) when the folder is damaged
    or was generated from another design than d."""
    from pendubot_codegen.contract import check_generated, content_hash, design_dict
    gen_json = generated / "design.json"
    if not gen_json.is_file():
        raise ConfigError(f"--generated = {str(generated)!r}: no design.json there "
                          "(run `pendubot generate --out DIR` first)")
    # the manifest's digests and design.json's hash over its content (tampering, damage)
    have = check_generated(generated)["hash"]
    want = content_hash(design_dict(d))
    if want != have:
        made_from = "another configuration"
        header = generated / "pdb_data.h"
        if header.is_file():
            for line in header.read_text().splitlines()[:6]:
                if "Configuration:" in line:
                    made_from = line.split("Configuration:", 1)[1].strip()
        raise ConfigError(
            f"--generated = {str(generated)!r}: holds design {have[:12]}... made from {made_from}, "
            f"but the configuration {Path(d.config.source).name} gives {want[:12]}...: pass the "
            f"--config it was made from, or generate a folder of this configuration's and pass it "
            f"(pendubot generate --config {d.config.source} --out DIR, then --generated DIR"
            + ("; the committed generated/ is the default configuration's" if generated.name == "generated"
               else "") + ")")
    return have


def c_controller(d, generated: Path):
    """The generated C controller for design d, built from `generated` if needed."""
    from pendubot.cside.cbinding import CController
    lib, have = generated_lib(d, generated)
    return CController(lib, have)


#: the route verify, bench and pil fly for controller.kind = "nmpc" by default: issue 20's
DEFAULT_ROUTE = "down-down,mid,up-up,up-down,mid"
DEFAULT_DWELL = 1.0


def route_options(args, cfg) -> tuple[tuple, float]:
    """(legs, dwell) of --route / --dwell for an NMPC configuration; for another those options
    are refused (they would be ignored)."""
    if cfg.controller.kind != "nmpc":
        for opt in ("route", "dwell"):
            if getattr(args, opt, None) is not None:
                raise ConfigError(f"--{opt}: for a configuration whose controller.kind is "
                                  f"\"nmpc\" ({cfg.source} has {cfg.controller.kind!r})")
        return (), 0.0
    from pendubot.nmpc.route import RouteSpec, check_spec, parse_route
    legs = parse_route(args.route or DEFAULT_ROUTE)
    dwell = DEFAULT_DWELL if args.dwell is None else args.dwell
    check_spec(RouteSpec(legs, dwell=dwell))
    return legs, dwell


def print_gap_table(title: str, rows: list) -> bool:
    """verify's table of (check, measure, value, limit, passed: True, False or None for
    skipped); True when nothing failed."""
    passed = all(row[4] is not False for row in rows)
    w = max(len(row[0]) for row in rows)
    print(title)
    print(f"{'check':<{w}}  {'value':>8}  {'limit':>8}  result  measure")
    for check, measure, value, limit, ok in rows:
        print(f"{check:<{w}}  {value:>8}  {limit:>8}  {'skip' if ok is None else 'pass' if ok else 'FAIL':<6}  {measure}")
    skipped = sum(row[4] is None for row in rows)
    print(("all checks passed" if passed else "SOME CHECKS FAILED")
          + (f" ({skipped} skipped)" if skipped else ""))
    return passed


def linear_mpc_options(args, cfg, defaults: dict) -> None:
    """Options of the linear MPC's checks (random states, seeds, cases: `defaults` holds
    their default values): set to the default when not given; for an NMPC configuration,
    whose checks fly a route and draw nothing, a given one is refused (it would be ignored)."""
    for opt, default in defaults.items():
        v = getattr(args, opt, None)
        if cfg.controller.kind == "nmpc":
            if v is not None:
                raise ConfigError(f"--{opt.replace('_', '-')}: for the linear MPC; the NMPC "
                                  "(controller.kind = \"nmpc\") flies a route (--route, --dwell)")
        elif v is None:
            setattr(args, opt, default)
