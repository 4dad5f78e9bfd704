"""What `pendubot identify` prints and writes: the table, the JSON, the held-out
figure, and the configuration TOML with the identified plant."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from pendubot_codegen.config import Config, ConfigError, Plant, config_from_dict
from pendubot_codegen.config_text import KEY_LINE

from pendubot.sim.simulate import json_safe

from .estimator import Result
from .mapping import IDENT_PARAMS, UNITS

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

PLANT_KEYS = ("m1", "l1", "lc1", "I1", "b1", "m2", "l2", "lc2", "I2", "b2", "g")


def holdout_rms(hold) -> list:
    """Per experiment: RMS of simulated - measured (q1, q2) on the held-out part."""
    out = []
    for h in hold:
        if h is None:
            out.append(None)
            continue
        _, qm, qs = h
        out.append([float(np.sqrt(np.mean((qs[:, i] - qm[:, i]) ** 2))) for i in range(2)])
    return out


def table_lines(res: Result, names_exps, hold_id, hold_cfg, truth: dict | None = None) -> list[str]:
    """The estimates with standard errors, the correlations, offsets, fits, warnings."""
    L = []
    s = res.solver
    L.append(f"IPOPT       {s['status']}, {s['iterations']} iterations, {s['wall_s']:.1f} s; "
             f"{s['variables']} variables, {s['constraints']} continuity constraints, "
             f"{s['residuals']} residuals")
    L.append(f"residual    {res.sigma:.3f} x the quantization std of "
             + ("each angle's encoder" if res.options.weight_by_resolution else "8000 counts/rev")
             + " (the covariance is scaled by it)")
    L.append("estimated   theta1..theta5 (eq. 3), viscous b1, b2 and Coulomb c1, c2 (N m, smooth sign "
             f"tanh(dq / {res.options.coulomb_width:g})), the actuator offset (applied torque u + offset): "
             "what the motion determines" + ("" if len(res.names) == len(IDENT_PARAMS) else
                                             f"; free: {', '.join(res.names)}"))
    hdr = f"{'parameter':<9} {'initial':>11} {'estimate':>12} {'std error':>10} {'rel':>8}  {'unit':<7} largest |correlation|"
    if truth:
        hdr += "   truth (error)"
    L.append(hdr)
    free = list(res.names)
    for n in IDENT_PARAMS:
        e = res.estimate[n]
        if n in res.se:
            se = res.se[n]
            rel = "-" if e == 0 else f"{100 * se / abs(e):.2f} %" if se < 10 * abs(e) else "> 1000 %"
            i = free.index(n)
            c = np.abs(np.array(res.corr[i], float))
            c[i] = -1
            j = int(np.nanargmax(c)) if len(free) > 1 else None
            cor = f"{res.corr[i][j]:+.3f} with {free[j]}" if j is not None else "-"
            row = f"{n:<9} {res.initial[n]:>11.5g} {e:>12.6g} {se:>10.2g} {rel:>8}  {UNITS[n]:<7} {cor}"
        else:
            row = f"{n:<9} {res.initial[n]:>11.5g} {e:>12.6g} {'(fixed)':>10} {'':>8}  {UNITS[n]:<7} -"
        if truth:
            t = truth.get(n)
            row += ("   -" if t is None else f"   {t:.6g} ({100 * (e / t - 1):+.2f} %)" if t != 0
                    else f"   {t:.6g} (error {e - t:+.2g})")
        L.append(row)
    L.append("correlation " + " ".join(f"{n:>7}" for n in free))
    for i, n in enumerate(free):
        L.append(f"  {n:<9} " + " ".join(f"{res.corr[i][j]:+7.3f}" for j in range(len(free))))
    for name, o, ose, fr, hi, hc in zip(names_exps, res.offsets, res.offsets_se, res.rms, hold_id, hold_cfg):
        L.append(f"{name}: sensor offsets q1 {o[0]:+.2e} +- {ose[0]:.1e}, q2 {o[1]:+.2e} +- {ose[1]:.1e} rad; "
                 f"fit RMS q1 {fr[0]:.2e}, q2 {fr[1]:.2e} rad")
        if hi is not None:
            L.append(f"{'':{len(name)}}  held out, simulated from its first sample: RMS q1 {hi[0]:.2e}, "
                     f"q2 {hi[1]:.2e} rad (the configuration's plant: q1 {hc[0]:.2e}, q2 {hc[1]:.2e})")
    for w in res.warnings:
        L.append(f"WARNING     {w}")
    return L


def result_dict(res: Result, names_exps, hold_id, hold_cfg, plant: Plant, truth=None) -> dict:
    free = list(res.names)
    return {
        "estimated": free,
        "parameters": {n: {"estimate": res.estimate[n], "initial": res.initial[n],
                           "std_error": res.se.get(n), "unit": UNITS[n], "free": n in res.se}
                       for n in IDENT_PARAMS},
        "correlation": {"names": free, "matrix": np.asarray(res.corr, float).tolist()},
        "experiments": [{"name": nm, "offsets": list(o), "offsets_std_error": list(ose),
                         "fit_rms": fr, "fit_samples": fs, "holdout_rms": hi, "holdout_rms_config": hc}
                        for nm, o, ose, fr, fs, hi, hc in zip(names_exps, res.offsets, res.offsets_se,
                                                             res.rms, res.fit_samples, hold_id, hold_cfg)],
        "residual_sigma": res.sigma, "warnings": res.warnings, "at_bound": res.at_bound,
        "solver": res.solver,
        "options": {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(res.options).items()},
        "table1": {k: getattr(plant, k) for k in PLANT_KEYS},
        "table1_rule": "m1, m2, l2, g kept (configuration or --masses); l1 = theta3/theta5, "
                       "lc2 = theta5/m2, I2 = theta2 - m2 lc2^2, lc1 = (theta4 - m2 l1)/m1, "
                       "I1 = theta1 - m1 lc1^2 - m2 l1^2",
        **({"truth": truth} if truth else {}),
    }


def write_json(d: dict, path) -> None:
    Path(path).write_text(json.dumps(json_safe(d), indent=2) + "\n", encoding="utf-8")


def plot_holdout(hold_id, hold_cfg, names_exps, path) -> bool:
    """Measured vs simulated angles on the held-out parts (identified and configuration
    models), one row per angle and a column per experiment. False: nothing held out."""
    cols = [i for i, h in enumerate(hold_id) if h is not None]
    if not cols:
        return False
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, len(cols), figsize=(9 * len(cols) ** 0.5 + 3, 6), sharex="col", squeeze=False)
    for c, i in enumerate(cols):
        t, qm, qs = hold_id[i]
        qc = hold_cfg[i][2]
        for r, lab in enumerate(("$q_1$ [rad]", "$q_2$ [rad]")):
            ax = axes[r, c]
            ax.plot(t, qm[:, r], color="k", lw=1.6, label="measured")
            ax.plot(t, qs[:, r], color="tab:red", lw=1.0, ls="--", label="identified model")
            ax.plot(t, qc[:, r], color="tab:blue", lw=0.8, alpha=0.6, label="configuration's model")
            ax.set_ylabel(lab)
            ax.grid(alpha=0.3)
        axes[0, c].set_title(f"{Path(names_exps[i]).name}: held-out part, simulated from its first sample")
        axes[1, c].set_xlabel("t [s]")
    axes[0, 0].legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def updated_toml(cfg: Config, plant: Plant, res: Result, data_names) -> str:
    """The configuration file `cfg` came from, with [plant] replaced by the identified
    plant (comments and every other section kept) and the Coulomb frictions as comments
    (the design has no Coulomb term). Checked by loading before it is returned."""
    text = Path(cfg.source).read_text(encoding="utf-8")
    out, section, seen = [], None, set()
    lines = text.splitlines()
    for ln in lines:
        s = ln.strip()
        if s.startswith("["):
            if section == "plant":
                out += _missing(plant, seen)
            section = s.strip("[]").strip()
        m = KEY_LINE.match(ln)
        if section == "plant" and m and m.group(2) in PLANT_KEYS:
            k = m.group(2)
            seen.add(k)
            v = getattr(plant, k)
            ident = k not in ("m1", "m2", "l2", "g") and getattr(cfg.plant, k) != v
            comment = (m.group(6) or "").strip()
            if ident:
                comment = (comment + "; identified") if comment else "# identified"
            out.append(f"{m.group(1)}{k}{m.group(3)}{v!r}" + (f"  {comment}" if comment else ""))
            continue
        out.append(ln)
    if section == "plant":
        out += _missing(plant, seen)
    e = res.estimate
    head = [f"# Plant identified by `pendubot identify` from {', '.join(Path(n).name for n in data_names)}",
            "# (theta1..theta5 " + " ".join(f"{e[f'theta{i}']:.6g}" for i in range(1, 6))
            + f"; b1 {e['b1']:.6g}, b2 {e['b2']:.6g} N m s;",
            f"#  Coulomb c1 {e['c1']:.6g}, c2 {e['c2']:.6g} N m: not configuration keys, the design "
            "has no Coulomb term).",
            f"# actuator_offset = {e['offset']!r}  # N m, the applied torque is u + offset"
            + (f" (+- {res.se['offset']:.2g}, estimated)" if "offset" in res.se else " (fixed, not estimated)")
            + ": not a configuration key (the design ignores it); a rig can subtract it from its command.",
            "# Table 1 from the thetas: m1, m2, l2, g kept; l1 = theta3/theta5, lc2 = theta5/m2,",
            "# I2 = theta2 - m2 lc2^2, lc1 = (theta4 - m2 l1)/m1, I1 = theta1 - m1 lc1^2 - m2 l1^2.", ""]
    new = "\n".join(head + out) + "\n"
    try:
        config_from_dict(tomllib.loads(new), source="<identified>")
    except (ConfigError, tomllib.TOMLDecodeError) as exc:
        raise ConfigError(f"the identified configuration does not load: {exc}") from None
    return new


def _missing(plant: Plant, seen) -> list[str]:
    return [f"{k} = {getattr(plant, k)!r}  # identified" for k in PLANT_KEYS if k not in seen]
