"""`pendubot generate` and `pendubot build`: a configuration's C code, then its CMake build.
"""
from __future__ import annotations

import sys
from pathlib import Path

from pendubot.command_common import load_design


def cmd_generate(args) -> int:
    from pendubot_codegen.export import generate
    cfg, d = load_design(args)
    res = generate(d, Path(args.out))
    print(f"config      {cfg.source}")
    print(f"design hash {res['hash']}")
    print(f"wrote       {len(res['files'])} files into {args.out}")
    from pendubot_codegen import _reproducible
    for line in _reproducible.notes():
        print(f"note: {line}", file=sys.stderr)
    return 0


def cmd_build(args) -> int:
    from pendubot.cside.build import build
    lib = build(Path(args.generated), Path(args.build_dir) if args.build_dir else None,
                sanitize=args.sanitize)
    print(f"built       {lib}")
    nmpc = lib.with_name("libpdb_nmpc.a")
    if nmpc.is_file() and (Path(args.generated) / "pdb_nmpc_data.h").is_file():   # kind "nmpc"
        print(f"built       {nmpc} (the NMPC)")
    route = lib.with_name("libpdb_route.so")
    if route.is_file() and (Path(args.generated) / "pdb_route_data.h").is_file():
        print(f"built       {route} and libpdb_route.a (the route supervisor, runtime_c/pdb_route.c)")
    from pendubot_codegen.config import NMPC_ESTIMATOR_DIR
    own = Path(args.generated) / NMPC_ESTIMATOR_DIR
    if (own / "pdb_data.h").is_file():   # [nmpc.estimator]: the NMPC's own estimator's library
        est = build(own, Path(args.build_dir) / NMPC_ESTIMATOR_DIR if args.build_dir else None,
                    sanitize=args.sanitize)
        print(f"built       {est} (the NMPC's estimator, [nmpc.estimator])")
    return 0
