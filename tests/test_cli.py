"""The command line as a user meets it: what it writes and prints."""
import csv
import json

import numpy as np

from pendubot.cli import main
from pendubot_codegen.contract import read_design_json


def test_design_writes_the_contract(tmp_path, capsys, design):
    assert main(["design", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "eig(Phi)" in out and "QP          100 variables, 206 rows" in out
    body = read_design_json(tmp_path / "design.json")     # hash verified on read
    for key in ("A", "B", "Ad", "Bd", "K", "P", "K_lq", "P_lq", "A_mpc", "B_mpc", "Phi",
                "W", "alpha_lo", "alpha_hi", "M", "Nu", "Mdu", "Ndu", "G", "H", "s", "config"):
        assert key in body, key
    np.testing.assert_array_equal(np.array(body["K"]), design.K)    # repr floats round-trip
    np.testing.assert_array_equal(np.array(body["Aqp"]), design.Aqp)
    assert body["config"]["mpc"]["N"] == 100


def test_tampered_design_json_is_refused(tmp_path):
    main(["design", "--out", str(tmp_path)])
    p = tmp_path / "design.json"
    body = json.loads(p.read_text())
    body["s"] = 2.0
    p.write_text(json.dumps(body))
    try:
        read_design_json(p)
    except ValueError as e:
        assert "hash does not match" in str(e)
    else:
        raise AssertionError("a tampered design.json was accepted")


def test_simulate_writes_trajectory_metrics_and_figures(tmp_path, capsys):
    rc = main(["simulate", "--duration", "3", "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert "switch to balancing at" in out or "never switched" in out
    assert rc in (0, 1)
    with open(tmp_path / "trajectory.csv") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["t", "q1", "dq1", "q2", "dq2", "u", "mode", "qp_iterations", "status"]
    assert len(rows) == 1 + 300
    m = json.loads((tmp_path / "metrics.json").read_text())
    for key in ("switch_time_s", "balanced", "final_error", "max_abs_u", "max_abs_du_balancing",
                "qp_iterations_max", "mode_switches"):
        assert key in m
    for fig in ("fig6_states.png", "fig5_snapshots.png"):
        assert (tmp_path / fig).stat().st_size > 10_000


def test_bad_arguments_exit_2(tmp_path, capsys):
    assert main(["simulate", "--duration", "-1", "--out", str(tmp_path)]) == 2
    assert "--duration = -1.0: must be > 0" in capsys.readouterr().err
    assert main(["campaign", "--scenario", "configs/campaigns/nominal.toml", "--runs", "0"]) == 2
    assert "--runs = 0: must be in [1, 10000000]" in capsys.readouterr().err
    assert main(["campaign", "--scenario", "nothere.toml"]) == 2
    assert "nothere.toml: cannot read the scenario" in capsys.readouterr().err
    assert main(["campaign", "--replay", "out"]) == 2
    for bad in ("0", "-480", "nan", "inf"):
        assert main(["pil", "--mhz", bad]) == 2
        assert f"--mhz = {float(bad)!r}: must be a finite number > 0" in capsys.readouterr().err


def test_simulate_with_the_c_controller(tmp_path, capsys):
    from pathlib import Path
    gen = Path(__file__).resolve().parents[1] / "generated"
    rc = main(["simulate", "--controller", "c", "--generated", str(gen), "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0 and "balanced to the end     yes" in out
    assert json.loads((tmp_path / "metrics.json").read_text())["controller"] == "c"


def test_simulate_c_refuses_another_design(tmp_path, capsys):
    from pathlib import Path
    gen = Path(__file__).resolve().parents[1] / "generated"
    cfgfile = tmp_path / "other.toml"
    cfgfile.write_text((gen.parent / "configs" / "paper.toml").read_text().replace("r = 1.0", "r = 2.0"))
    rc = main(["simulate", "--config", str(cfgfile), "--controller", "c", "--generated", str(gen),
               "--out", str(tmp_path)])
    err = capsys.readouterr().err
    assert rc == 2 and "--config it was made from" in err and "made from paper.toml" in err


def test_verify_prints_the_gap_table_and_json(tmp_path, capsys):
    out = tmp_path / "verify.json"
    rc = main(["verify", "--states", "40", "--no-sanitizers", "--json", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    for what in ("model: f, jac, rk4, energies", "replay (plain)", "random states", "closed loop",
                 "all checks passed (2 skipped)"):
        assert what in text
    r = json.loads(out.read_text())
    assert r["passed"] and r["random"]["states"] == 40
    assert main(["verify", "--states", "0"]) == 2


def test_bench_prints_the_table_and_json(tmp_path, capfd):
    out = tmp_path / "bench.json"
    assert main(["bench", "--min-steps", "2000", "--states", "300", "--large-set", "300",
                 "--out", str(tmp_path), "--json", str(out)]) == 0
    text = capfd.readouterr().out      # file descriptor 1: what C code prints too
    assert "C step [daqp], balancing" in text and "C step [osqp], random states" in text
    # nothing from the exact solver (its banner, its infeasibility messages)
    assert "workspace_bytes" in text and "qpOASES" not in text and "ERROR" not in text
    assert (tmp_path / "bench_steps.png").stat().st_size > 10_000
    b = json.loads(out.read_text())
    assert b["default_backend"] == "daqp" and set(b["backends"]) == {"daqp", "osqp"}
    for be in b["backends"].values():
        for key in ("median", "p99", "max"):
            assert be["random_states"][key] > 0
        assert be["max_error_vs_exact"] >= 0
    assert b["backends"]["daqp"]["max_error_vs_exact"] <= 1e-9
    assert b["backends"]["daqp"]["large_set"]["states"] == 300
    fl = b["daqp_warm_start_floor"]
    assert fl["oracle_iterations_max"] == 1 and fl["oracle_vs_cold_max_gap"] <= 1e-9
    assert fl["qps"] > 0 and fl["hardest"]["active_rows"] > 0
    assert "feasible QPs: handed its own optimal working set" in text
    for mode in ("balancing", "swingup"):
        s = b["c_step_us"][mode]
        assert 0 < s["median"] <= s["p99"] <= s["max"]
    # the closed loop's balancing may need no QP at all (the planned swing-up hands over
    # near x*, where f = 0 is feasible): the solver's work is in the random states and
    # the large set above
    assert b["steps"] >= 2000 and b["qp_iterations"]["max"] >= b["qp_iterations"]["median"] >= 0
    assert 0 <= b["shortcut_fraction"] <= 1 and b["python_step_us"]["median"] > 0
    # the per-instance workspace is the C struct; ctypes agrees with the symbol table's view
    assert b["workspace_bytes"] > b["memory_bytes"]["per_instance"] > 8 * 206 * 3
    assert b["torque_gap_vs_python"] <= 1e-6
