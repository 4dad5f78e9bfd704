"""What the commands' glue shares: the design of --config, the checks of a number option
and of a seed, and a generated folder's hash check, its library and its C controller.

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
            f"--config it was made from, or regenerate it (pendubot generate --config ... --out {generated})")
    return have


def c_controller(d, generated: Path):
    """The generated C controller for design d, built from `generated` if needed."""
    from pendubot.cside.cbinding import CController
    lib, have = generated_lib(d, generated)
    return CController(lib, have)
