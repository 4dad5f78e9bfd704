"""Many gentle touches of the ideal plant, in Python: the reference controller's own success rate (tests)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pendubot_codegen.config import Config

from pendubot.sim.simulate import initial_state, metrics, simulate


@dataclass(frozen=True)
class Touch:
    q2: float    # initial pendulum angle offset from hanging, rad
    dq2: float   # initial pendulum rate, rad/s


def seeded_touches(n: int, seed: int = 0, max_angle: float = 0.15,
                   max_rate: float = 1.0) -> list[Touch]:
    """n touches with |angle| <= max_angle and 0.1 <= |rate| <= max_rate, either sign."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        rate = rng.uniform(0.1, max_rate) * rng.choice([-1.0, 1.0])
        out.append(Touch(float(rng.uniform(-max_angle, max_angle)), float(rate)))
    return out


def run_campaign(cfg: Config, make_controller, touches: list[Touch], duration: float = 15.0,
                 angle_tol: float = 1e-3) -> dict:
    """Simulate every touch; a run succeeds when it ends balanced within angle_tol."""
    controller = make_controller()
    runs = []
    for touch in touches:
        traj = simulate(cfg, controller, initial_state(cfg, touch.q2, touch.dq2), duration)
        m = metrics(traj, cfg)
        ok = m["balanced"] and m["max_abs_final_angle_error"] < angle_tol
        runs.append({"touch_q2": touch.q2, "touch_dq2": touch.dq2, "success": bool(ok),
                     "switch_time_s": m["switch_time_s"], "mode_switches": m["mode_switches"],
                     "max_abs_final_angle_error": m["max_abs_final_angle_error"]})
    times = np.array([r["switch_time_s"] for r in runs if r["success"]], float)
    summary = {
        "runs": len(runs),
        "successes": int(sum(r["success"] for r in runs)),
        "success_rate": float(np.mean([r["success"] for r in runs])) if runs else 0.0,
        "duration_s": duration,
    }
    if times.size:
        summary["switch_time_s"] = {"min": float(times.min()), "median": float(np.median(times)),
                                    "max": float(times.max()), "std": float(times.std())}
    return {"summary": summary, "runs": runs}
