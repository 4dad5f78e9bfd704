"""Our replica of DFKI's simulator (python/pendubot/integrations/dfki_sim.py) against
theirs, with our C controller behind their interface in both; and, with --their-benchmark,
their own robustness v2 benchmarker (analysis/benchmark.py) run on our controller.

Needs their package importable (it is not a dependency of ours). One way, from a
snapshot of github.com/dfki-ric-underactuated-lab/double_pendulum in DIR:

    pip install --no-deps --target /tmp/dp_pkg DIR/src/python
    pip install --target /tmp/dp_deps pandas sympy
    PYTHONPATH=/tmp/dp_pkg:/tmp/dp_deps python benchmarks/dfki_crosscheck.py \\
        --config configs/dfki_pendubot.toml --generated out/dfki [--their-benchmark]

Prints, per deterministic case (no random draws: theirs come from np.random, ours from a
seeded Generator), the largest state gap between the two simulations over 10 s and the
success of each; with --their-benchmark, their six scores beside our replica's.
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "python"))

from pendubot.integrations import dfki_scores as S  # noqa: E402
from pendubot.integrations.dfki_benchmark import load_dfki_scenario  # noqa: E402
from pendubot.integrations.dfki_sim import Imperfections, simulate  # noqa: E402
from pendubot.integrations.double_pendulum import HAVE_DOUBLE_PENDULUM, make_controller  # noqa: E402


def their_run(plant, controller, imp: Imperfections, t_final=10.0, dt=0.002):
    from double_pendulum.model.plant import DoublePendulumPlant
    from double_pendulum.simulation.simulation import Simulator
    p = DoublePendulumPlant(mass=[plant.m1, plant.m2], length=[plant.l1, plant.l2],
                            com=[plant.r1, plant.r2], damping=[plant.b1, plant.b2],
                            gravity=plant.g, coulomb_fric=[plant.cf1, plant.cf2],
                            inertia=[plant.I1, plant.I2], motor_inertia=plant.Ir,
                            torque_limit=[plant.tl1, plant.tl2])
    sim = Simulator(plant=p)
    sim.set_measurement_parameters(delay=imp.delay, delay_mode=imp.delay_mode if imp.delay else "None")
    sim.set_motor_parameters(u_responsiveness=imp.u_responsiveness)
    if imp.perturbation is not None:
        sim.set_disturbances(imp.perturbation)
    controller.reset()
    controller.init()
    T, X, U = sim.simulate(t0=0.0, x0=[0.0] * 4, tf=t_final, dt=dt, controller=controller,
                           integrator="runge_kutta")
    return np.asarray(X)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "dfki_pendubot.toml"))
    ap.add_argument("--generated", required=True)
    ap.add_argument("--their-benchmark", action="store_true",
                    help="also run their robustness v2 benchmarker (722 runs, one core)")
    a = ap.parse_args(argv)
    if not HAVE_DOUBLE_PENDULUM:
        print("their package (double_pendulum) is not importable: see this script's docstring")
        return 2
    sc = load_dfki_scenario(ROOT / "configs" / "campaigns" / "dfki" / "robustness_v2.toml")
    ctl = make_controller(a.config, a.generated, sc.measure, sc.hold)
    pulse = np.zeros((2, 5000))
    t = np.arange(5000) * 0.002
    pulse[0] = 3.0 * np.exp(-((t - 6.0) ** 2) / (2 * 0.07**2))
    cases = [("nominal", sc.plant, Imperfections()),
             ("cf2 = 0.1, Ir = 5e-5", sc.plant.with_(cf2=0.1, Ir=5e-5), Imperfections()),
             ("m2 x 1.1", sc.plant.with_(m2=sc.plant.m2 * 1.1), Imperfections()),
             ("responsiveness 0.5", sc.plant, Imperfections(u_responsiveness=0.5)),
             ("delay 0.016 s", sc.plant, Imperfections(delay=0.016, delay_mode="posvel")),
             ("3 N m pulse at 6 s", sc.plant, Imperfections(perturbation=pulse))]
    print(f"{'case':24s} {'max |x_theirs - x_ours|':>24s} {'theirs':>8s} {'ours':>8s}")
    for name, plant, imp in cases:
        xt = their_run(plant, ctl, imp)
        ctl.reset()
        ctl.init()
        xo = simulate(plant, ctl, (0.0,) * 4, 10.0, 0.002, imp).X
        n = min(len(xt), len(xo))
        gap = float(np.max(np.abs(xt[:n] - xo[:n])))
        st = S.final_success(xt[-1], sc.goal, sc.epsilon)
        so = S.final_success(xo[-1], sc.goal, sc.epsilon)
        print(f"{name:24s} {gap:24.2e} {str(st):>8s} {str(so):>8s}")
    if a.their_benchmark:
        from double_pendulum.analysis.benchmark import benchmarker
        from double_pendulum.analysis.benchmark_scores import (
            get_delay_score, get_measurement_noise_score, get_model_score,
            get_perturbation_score, get_unoise_score, get_uresponsiveness_score)
        from double_pendulum.model.model_parameters import model_parameters
        p = sc.plant
        mpar = model_parameters()
        mpar.set_mass([p.m1, p.m2]); mpar.set_length([p.l1, p.l2]); mpar.set_com([p.r1, p.r2])
        mpar.set_inertia([p.I1, p.I2]); mpar.set_damping([0.0, 0.0]); mpar.set_cfric([0.0, 0.0])
        mpar.set_motor_inertia(0.0); mpar.set_gravity(p.g); mpar.set_torque_limit([p.tl1, p.tl2])
        mpar.set_gear_ratio(p.gr)
        np.random.seed(0)
        ben = benchmarker(controller=ctl, x0=[0.0] * 4, dt=0.002, t_final=10.0,
                          goal=[math.pi, 0, 0, 0], epsilon=[0.35, 0.35, 1.0, 1.0],
                          check_only_final_state=True, integrator="runge_kutta")
        ben.set_model_parameter(model_pars=mpar)
        c = {x.name: x for x in sc.criteria}
        lv = {k: np.array([v for lab, v in c["model"].levels(p) if lab == k])
              for k in dict.fromkeys(lab for lab, _ in c["model"].levels(p))}
        t0 = time.perf_counter()
        res = ben.benchmark(
            compute_model_robustness=True, compute_noise_robustness=True,
            compute_unoise_robustness=True, compute_uresponsiveness_robustness=True,
            compute_delay_robustness=True, compute_perturbation_robustness=True,
            mpar_vars=list(lv), modelpar_var_lists=lv, meas_noise_mode="vel",
            meas_noise_sigma_list=np.array(c["measurement_noise"].values),
            u_noise_sigma_list=np.array(c["u_noise"].values),
            u_responses=np.array(c["u_responsiveness"].values), delay_mode="posvel",
            delays=np.array(c["delay"].values), perturbation_repetitions=50,
            perturbations_per_joint=3, perturbation_min_t_dist=1.0,
            perturbation_sigma_minmax=[0.05, 0.1], perturbation_amp_minmax=[0.5, 5.0])
        scores = {"model": get_model_score(res), "measurement_noise": get_measurement_noise_score(res),
                  "u_noise": get_unoise_score(res), "u_responsiveness": get_uresponsiveness_score(res),
                  "delay": get_delay_score(res), "perturbation": get_perturbation_score(res)}
        print(f"\ntheir benchmarker on our controller ({time.perf_counter() - t0:.0f} s):")
        print("| " + " | ".join(scores) + " | overall |")
        print("|" + "---|" * (len(scores) + 1))
        print("| " + " | ".join(f"{v:.3f}" for v in scores.values())
              + f" | {np.mean(list(scores.values())):.3f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
