"""controller.kind = "nmpc" through the pipeline (configs/route.toml): `pendubot generate`
writes the NMPC's files beside the linear MPC's (deterministic, in the manifest, gone when
the kind is "lmpc" again), `pendubot build` compiles them into libpdb_nmpc.a, which links
into one program with the linear MPC's libpdb.a (no clashing names); `pendubot verify` runs
the C beside the Python RTI along a route (C and Python are independent implementations:
the RTI in numpy + CasADi, the C port with its own Riccati IPM), `pendubot bench` replays the
recorded calls (refusing a recording that is not the loop), `pendubot pil` replays them on
the Cortex-M7 under QEMU (skipped without the cross tools unless PDB_REQUIRE_PIL=1)."""
from __future__ import annotations

import ctypes as C
import dataclasses
import filecmp
import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from pendubot_codegen.config import load_config
from pendubot_codegen.design import make_design
from pendubot_codegen.export import NMPC_FILES, generate

from pendubot.cli import main

REPO = Path(__file__).resolve().parents[1]
ROUTE_CFG = REPO / "configs" / "route.toml"
SHORT = ["--route", "down-down,mid", "--dwell", "0.5"]


@pytest.fixture(scope="module")
def gen(tmp_path_factory):
    out = tmp_path_factory.mktemp("route-gen")
    assert main(["generate", "--config", str(ROUTE_CFG), "--out", str(out)]) == 0
    return out


def test_generate_writes_the_nmpc_beside_the_lmpc(gen, tmp_path):
    for name in NMPC_FILES + ("pdb_data.h", "pdb_model.c", "design.json"):
        assert (gen / name).is_file(), name
    manifest = (gen / "MANIFEST.sha256").read_text()
    assert all(name in manifest for name in NMPC_FILES)
    h = (gen / "pdb_nmpc_data.h").read_text()
    cfg = load_config(ROUTE_CFG)
    assert f"#define PDB_NMPC_N {cfg.nmpc.N} " in h
    assert json.loads((gen / "design.json").read_text())["config"]["controller"]["kind"] == "nmpc"
    # deterministic: a second generation is byte for byte the first
    again = tmp_path / "again"
    assert main(["generate", "--config", str(ROUTE_CFG), "--out", str(again)]) == 0
    names = sorted(p.name for p in gen.iterdir() if p.is_file())
    assert names == sorted(p.name for p in again.iterdir() if p.is_file())
    assert all(filecmp.cmp(gen / n, again / n, shallow=False) for n in names)
    # the same folder generated for the linear MPC: the NMPC's files are gone
    lmpc = dataclasses.replace(cfg, controller=dataclasses.replace(cfg.controller, kind="lmpc"))
    generate(make_design(lmpc), again)
    assert not any((again / n).exists() for n in NMPC_FILES)
    assert not any(n in (again / "MANIFEST.sha256").read_text() for n in NMPC_FILES)


def test_build_links_the_nmpc_with_the_linear_mpc(gen, tmp_path, capsys):
    """libpdb_nmpc.a (strict flags) and libpdb.a in one program: the NMPC's QP names
    (pdb_ocp_qp_*) do not clash with the linear MPC's pdb_qp_*, both initialize."""
    assert main(["build", "--generated", str(gen), "--build-dir", str(tmp_path / "b")]) == 0
    assert "libpdb_nmpc.a (the NMPC)" in capsys.readouterr().out
    src = tmp_path / "both.c"
    src.write_text('#include "pdb_controller.h"\n#include "pdb_nmpc.h"\nint main(void)\n{\n'
                   "    static pdb_ws_t ws;\n    static pdb_nmpc_ws_t nws;\n"
                   "    return (pdb_init(&ws) != PDB_OK) + 2 * (pdb_nmpc_init(&nws) != PDB_NMPC_OK);\n}\n")
    exe = tmp_path / "both"
    subprocess.run(["cc", "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", f"-I{gen}",
                    f"-I{REPO / 'runtime_c'}", str(src), str(tmp_path / "b" / "libpdb.a"),
                    str(tmp_path / "b" / "libpdb_nmpc.a"), "-lm", "-o", str(exe)], check=True)
    assert subprocess.run([str(exe)]).returncode == 0


def _run_json(cmd: str, folder, tmp_path, capsys, *extra) -> tuple[int, str, dict]:
    """`pendubot CMD` on route.toml's short route and `folder`: exit code, what it printed,
    its --json report."""
    js = tmp_path / f"{cmd}.json"
    rc = main([cmd, "--config", str(ROUTE_CFG), "--generated", str(folder), "--build-dir",
               str(tmp_path / f"{cmd}-build"), *extra, "--json", str(js)] + SHORT)
    return rc, capsys.readouterr().out, json.loads(js.read_text())


def test_verify_nmpc(gen, tmp_path, capsys):
    rc, out, r = _run_json("verify", gen, tmp_path, capsys)
    assert rc == 0, out
    assert r["route"]["complete_c"] and r["route"]["complete_python"]
    assert r["route"]["max_torque_gap"] <= 1e-9
    assert r["sanitized"]["passed"] and not r["sanitized"]["report"]
    assert r["nlp"]["samples"] >= 10 and r["nlp"]["converged"] >= 1
    assert r["failure_paths"] == {**r["failure_paths"], "before_reset": 5, "nan_step": 4,
                                  "before_reset_u_written": False, "passed": True}
    assert r["task_leg"]["passed"] and r["task_leg"]["max_torque_gap"] <= 1e-9
    assert r["cold"]["passed"] and r["cold"]["capped"] > 0
    assert "RTI vs converged NLP" in out


def test_verify_refuses_another_folder_and_misplaced_options(gen, tmp_path, capsys):
    paper = REPO / "configs" / "paper.toml"
    # the route's folder for the paper's (lmpc) configuration: another design
    assert main(["verify", "--config", str(paper), "--generated", str(gen)]) == 2
    # --route is the NMPC's
    assert main(["verify", "--config", str(paper), "--route", "mid,up-up"]) == 2
    assert main(["pil", "--config", str(paper), "--dwell", "1"]) == 2
    assert main(["pil", "--config", str(ROUTE_CFG), "--generated", str(gen), "--cases", "5"]) == 2
    assert main(["bench", "--config", str(paper), "--route", "mid,up-up"]) == 2
    # the linear MPC's draws mean nothing to the NMPC: refused, not ignored
    for cmd, opt in (("verify", "--states"), ("verify", "--seed"), ("bench", "--large-set"),
                     ("bench", "--seed"), ("pil", "--seed")):
        assert main([cmd, "--config", str(ROUTE_CFG), "--generated", str(gen), opt, "3"]) == 2, (cmd, opt)
    # nmpc.qp_solver = "daqp" has no C: generate refuses it
    import tomllib
    from pendubot_codegen.config import config_from_dict
    raw = tomllib.loads(ROUTE_CFG.read_text())
    raw["nmpc"]["qp_solver"] = "daqp"
    from pendubot_codegen.config import ConfigError
    with pytest.raises(ConfigError, match="qp_solver"):
        generate(make_design(config_from_dict(raw)), tmp_path / "daqp")
    # a folder generated without the NMPC (the route's configuration as lmpc): named
    cfg = load_config(ROUTE_CFG)
    lm = tmp_path / "lm"
    generate(make_design(dataclasses.replace(cfg, controller=dataclasses.replace(
        cfg.controller, kind="lmpc"))), lm)
    assert main(["verify", "--config", str(ROUTE_CFG), "--generated", str(lm)] + SHORT) == 2
    err = capsys.readouterr().err
    assert "another" in err or "generated from" in err


def test_bench_nmpc_replays_the_loop(gen, tmp_path, capsys):
    out = tmp_path / "bench"
    assert main(["bench", "--config", str(ROUTE_CFG), "--generated", str(gen), "--out", str(out),
                 "--min-steps", "200"] + SHORT) == 0
    text = capsys.readouterr().out
    assert "| latency (measurement to torque, with a reset or new weights) |" in text
    b = json.loads((out / "bench_nmpc.json").read_text())
    assert b["samples"] > 0 and b["repeats"] >= 10 and b["complete"]
    assert b["feedback_us"]["max"] > 0 and b["qp_iterations"]["max"] >= 1
    assert (out / "bench_nmpc.png").stat().st_size > 0


def test_replay_refuses_a_recording_that_is_not_the_loop(gen, tmp_path):
    from pendubot.cside import bench_nmpc as BN
    from pendubot.cside.nmpc_record import INIT, SAMPLES, STEP, record_route
    from pendubot.nmpc.problem import ocp_from_config
    from pendubot.nmpc.route import RouteSpec
    cfg = load_config(ROUTE_CFG)
    ocp = ocp_from_config(cfg)
    lib = BN.build_bench_lib(ocp, gen, tmp_path)
    run, rec, (_, u_leg) = record_route(ocp, lib, RouteSpec(("down-down", "mid"), dwell=0.3),
                                        cfg.nmpc.hold_weights)
    kinds = [e[0] for e in rec.events]
    assert INIT in kinds          # the leg on the folder's constants follows the route
    assert BN.replay(lib, rec, 1)["samples"] == len(run.u) + len(u_leg) == sum(
        k in SAMPLES for k in kinds)
    k = next(i for i, e in enumerate(rec.events) if e[0] == STEP and i > 20)
    kind, x, s, i, st = rec.events[k]
    rec.events[k] = (kind, x + np.array([0.0, 0.0, 1e-3, 0.0]), s, i, st)   # another state
    with pytest.raises(RuntimeError, match="not the recorded loop"):
        BN.replay(lib, rec, 1)
    rec.events[k] = (kind, x, s, i, st)
    ev0, refs, Ps, Ws = (np.ascontiguousarray(a, float) for a in rec.arrays())
    n = len(ev0)
    ws = C.create_string_buffer(lib.lib.pdb_nmpc_ws_size())

    def call(ev):
        u, t = np.zeros(n), np.zeros(2 * n)
        st_, it = np.zeros(n, np.intc), np.zeros(n, np.intc)
        return BN.call_replay(lib, ws, ev, refs, Ps, Ws, u, st_, it, t)
    assert call(ev0) == 0
    # the harness refuses an unknown kind and an index outside its table (or not a whole
    # number, or NaN) instead of reading past it
    for col, v in ((0, 7.0), (0, 2.5), (0, np.nan), (0, -1e300), (6, float(len(refs))), (6, -1.0),
                   (6, 0.5), (6, np.nan), (6, 1e300)):
        ev = ev0.copy()
        j = next(i for i, e in enumerate(ev) if e[0] == STEP) if col == 6 else 0
        ev[j, col] = v
        assert call(ev) == -1, (col, v)


def test_verify_catches_a_folder_whose_constants_are_not_the_configurations(gen, tmp_path, capsys):
    """The NMPC's generated Q changed (and the manifest written again, as a generator's bug
    would leave it): the route alone would not see it (every route call hands over its own
    weights and reference), the leg on the folder's constants does."""
    from pendubot_codegen.contract import write_manifest
    bad = tmp_path / "bad"
    shutil.copytree(gen, bad)
    c = (bad / "pdb_nmpc_data.c").read_text()
    head, rest = c.split("pdb_nmpc_Q[16] = {", 1)
    first, tail = rest.split(",", 1)
    (bad / "pdb_nmpc_data.c").write_text(head + "pdb_nmpc_Q[16] = {" + repr(float(first) * 5) + "," + tail)
    write_manifest(bad)
    rc, _, r = _run_json("verify", bad, tmp_path, capsys, "--no-sanitizers")
    assert rc == 1 and r["route"]["passed"] and not r["task_leg"]["passed"]


def _have_cross_tools() -> bool:
    return all(shutil.which(t) for t in ("arm-none-eabi-gcc", "qemu-system-arm"))


@pytest.mark.skipif(not _have_cross_tools() and os.environ.get("PDB_REQUIRE_PIL") != "1",
                    reason="no arm-none-eabi-gcc / qemu-system-arm")
def test_pil_nmpc(gen, tmp_path, capsys):
    """The host C's calls replayed on the Cortex-M7: the same torques (to 1e-9) and statuses,
    instruction counts and stack figures reported."""
    rc, out, r = _run_json("pil", gen, tmp_path, capsys)
    assert rc == 0, out
    assert r["passed"] and r["statuses_identical"]
    g = r["torque_gap"]
    assert g["pil_vs_host_c"] <= 1e-9 and g["host_c_vs_python"] <= 1e-9
    assert g["task_leg_host_c_vs_python"] <= 1e-9 and r["route"]["task_leg_samples"] > 0
    # the cold samples run QPs to the cap, so the figure at the cap is measured, not only
    # extrapolated, and the ones that ended there unsolved are counted by their status
    assert g["cold_host_c_vs_python"] <= 1e-9 and r["cold"]["samples"] > 0
    assert r["cold"]["at_cap"] > 0 and r["instructions"]["measured_at_cap"] is not None
    assert 0 < r["cold"]["capped"] <= r["cold"]["at_cap"]
    ins = r["instructions"]
    assert 0 < ins["feedback"]["median"] <= ins["sample"]["max"]
    assert r["stack_static"]["feedback"]["without_recursion"] > 0
    assert r["workspace_bytes"] > 0 and r["sizes"]["text"] > 0
    assert "instructions median" in out
