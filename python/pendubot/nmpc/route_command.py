"""`pendubot simulate --route A,B,C [--dwell S] [--controller python|c]`: the NMPC of the
configuration's [nmpc] table (the Python RTI, or its generated C built into --out/nmpc_c)
moving the pendubot leg by leg on the nominal plant; route.json (per-leg metrics),
route.csv and route.png in --out. On a simulated rig, many runs: `pendubot campaign
--scenario configs/campaigns/route*.toml` (nmpc/route_campaign.py)."""
from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

from pendubot_codegen.config import ConfigError, load_config
from pendubot_codegen.task import EQUILIBRIA

from pendubot.command_common import check_number

from .problem import ocp_from_config
from .route import RouteSpec, check_spec, parse_route, route_metrics, run_route
from .route_figure import fig_route


def cmd_route(args) -> int:
    if args.duration is not None:
        raise ConfigError("--duration: not with --route (it lasts until its last leg's dwell ends, "
                          "or a leg's timeout)")
    legs = parse_route(args.route)
    spec = RouteSpec(legs, dwell=args.dwell if args.dwell is not None else 2.0)
    check_spec(spec)
    cfg = load_config(args.config)
    ocp = ocp_from_config(cfg)
    if cfg.nmpc.swing_up != "nmpc":
        print(f'note: nmpc.swing_up = "{cfg.nmpc.swing_up}" is for the route campaigns; '
              "simulate --route flies every leg with the NMPC", file=sys.stderr)
    # the start: the first equilibrium with the configuration's touch (as `simulate`'s)
    s = cfg.simulation
    x0 = np.array(EQUILIBRIA[legs[0]], float)
    for name, lim, i, default in (("touch_q2", math.pi, 2, s.touch_q2), ("touch_dq2", 100.0, 3, s.touch_dq2)):
        v = getattr(args, name)
        if v is not None:
            check_number("--" + name.replace("_", "-"), v, -lim, lim, "rad" if i == 2 else "rad/s")
        x0[i] += default if v is None else v
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)

    def progress(leg, k):
        if k % 100 == 0:
            print(f"\r  leg {leg + 1}/{len(legs) - 1} ({legs[leg + 1]}): {k * ocp.dt:.1f} s simulated",
                  end="", file=sys.stderr, flush=True)
    rti = None
    if args.controller == "c" and getattr(args, "generated", None):
        # the C of the folder named (its design checked against the configuration's)
        from pendubot.command_common import generated_hash, load_design
        from pendubot.cside.nmpc_cbinding import load_generated
        from .route import CRti
        _, d = load_design(args)
        generated_hash(d, Path(args.generated))
        rti = CRti(ocp, None, lib=load_generated(ocp, Path(args.generated), out / "nmpc_c"))
    elif args.controller == "c":
        print(f"note: --controller c without --generated: the NMPC's C generated and built into "
              f"{out / 'nmpc_c'}", file=sys.stderr)
    elif getattr(args, "generated", None):
        raise ConfigError("--generated: for --controller c (the Python RTI needs no folder)")
    run = run_route(ocp, spec, x0=x0, progress=progress, controller=args.controller,
                    build_dir=out / "nmpc_c", hold=cfg.nmpc.hold_weights, rti=rti)
    print(file=sys.stderr)
    m = route_metrics(run)
    m.update({"config": str(Path(cfg.source).resolve()), "N": ocp.N, "dt": ocp.dt,
              "u_bounds": [ocp.u_min, ocp.u_max], "du_bounds": [ocp.du_min, ocp.du_max],
              "controller": args.controller})
    (out / "route.json").write_text(json.dumps(m, indent=1) + "\n", encoding="utf-8")
    with open(out / "route.csv", "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(["t", "leg", "q1", "dq1", "q2", "dq2", "u", "q1_ref", "q2_ref"])
        for i in range(len(run.t)):
            w.writerow([f"{run.t[i]:.4f}", int(run.leg[i])] + [f"{v:.9g}" for v in run.x[i]]
                       + [f"{run.u[i]:.9g}", f"{run.x_ref[i][0]:.9g}", f"{run.x_ref[i][2]:.9g}"])
    fig_route(run, out / "route.png", (ocp.u_min, ocp.u_max))
    print(f"route {' -> '.join(legs)} ({'generated C' if args.controller == 'c' else 'Python'} NMPC N = {ocp.N}, dt = {ocp.dt} s, |u| <= {ocp.u_max} N m; "
          f"dwell {spec.dwell} s)")
    for leg in m["legs"]:
        t = leg["time_to_reach_s"]
        print(f"  -> {leg['target']:9s} " + (f"reached in {t:5.2f} s" if t is not None else "NOT reached")
              + f", max |u| {leg['max_abs_u']:.3f} N m, max |du| {leg['max_abs_du']:.3f} N m/sample"
              + ("" if leg["within_bounds"] else "  OUT OF BOUNDS"))
    print(f"route {'complete' if m['complete'] else 'INCOMPLETE'} in {m['duration_s']:.2f} s")
    print(f"wrote {out}/route.json, route.csv, route.png")
    return 0 if m["complete"] else 1
