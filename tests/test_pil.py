"""Processor in the loop: the generated controller cross-compiled for a Cortex-M7
and run under QEMU (mps2-an500) gives the host C's torques."""
import json
import os
import shutil
from pathlib import Path

import pytest

from pendubot.cli import main

HAVE_TOOLS = shutil.which("arm-none-eabi-gcc") is not None and shutil.which("qemu-system-arm") is not None
# .ci/run installs the tools and sets PDB_REQUIRE_PIL=1: there, missing tools fail
pytestmark = pytest.mark.skipif(not HAVE_TOOLS and os.environ.get("PDB_REQUIRE_PIL") != "1",
                                reason="needs gcc-arm-none-eabi, libnewlib-arm-none-eabi, qemu-system-arm")


def test_pil_matches_the_host_c_bit_for_bit(tmp_path, capsys):
    out = tmp_path / "pil.json"
    rc = main(["pil", "--build-dir", str(tmp_path / "pil"), "--cases", "60", "--json", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    r = json.loads(out.read_text())
    assert r["passed"] and r["closed_loop"]["mode_mismatches"] == 0
    assert r["closed_loop"]["max_torque_gap"] <= 1e-6 and r["cases"]["max_torque_gap"] <= 1e-6
    assert r["host"]["max_abs_difference_to_pil"] == 0.0
    # the angle step (the configured estimator) on the board, against the Python reference
    a = r["angle_step"]
    assert a["max_torque_gap"] <= 1e-6 and a["mode_mismatches"] == 0 and a["steps"] > 500
    assert a["instructions_balancing_median"] > ins_floor(r) and "angle step  " in text
    assert r["cases"]["qp_iterations_max"] > 10          # the cases exercise the QP
    assert r["sizes"]["text"] > 100_000 and r["sizes"]["bss"] > 0
    assert 0 < r["stack_measured_bytes"] < 32 * 1024
    assert r["stack_static"]["chain"][0] == "pdb_step" and r["stack_static"]["without_recursion"] > 0
    assert "stack       measured high-water" in text
    ins = r["instructions"]
    assert ins["per_iteration"] > 0 and not ins["at_cap_measured"]
    # the steepest slope of the sweep is an iteration on a large working set
    assert ins["per_iteration_large_working_set"] > 0 and ins["cap_conservative_at_mhz"] > 0
    # the counter measures the work done: a cold case's count follows its QP iterations
    import numpy as np
    from pendubot.target import pil
    lines = pil.run_qemu(Path(r["elf"]))
    out = pil.parse_output(lines, r["closed_loop"]["steps"], r["cases"]["n"])
    qp = out.cases[:, 3] > 0
    assert np.corrcoef(out.cases[qp, 3], out.cases[qp, 4])[0, 1] > 0.9
    assert ins["swingup"]["max"] < ins["balancing"]["max"] <= ins["cases"]["max"] < ins["at_cap"]
    # the sweep: only caps some case exceeds; a case that reaches a cap reaches every smaller one
    sweep = ins["sweep"]
    assert sweep and all(c["cap"] < r["cases"]["qp_iterations_max"] for c in sweep)
    assert [c["capped"] for c in sweep] == sorted((c["capped"] for c in sweep), reverse=True)
    assert sweep[0]["capped"] > 0 and sweep[0]["worst"] < ins["cases"]["max"]
    # -icount makes the counts repeatable: a second run prints the same
    assert pil.run_qemu(Path(r["elf"])) == lines
    assert "instructions per step (QEMU -icount" in text and "cap sweep" in text


def test_pil_with_the_closed_loop_only(tmp_path, capsys):
    """--cases 0: the firmware still builds (C99 has no empty array) and reports."""
    rc = main(["pil", "--build-dir", str(tmp_path / "pil"), "--cases", "0"])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "cases       0 balancing cases" in text and "no smaller cap swept" in text


def test_pil_with_the_osqp_backend(tmp_path, cfg, capsys):
    """The other backend's generated solver builds and runs on the Cortex-M7 too."""
    import dataclasses

    from pendubot_codegen.design import make_design
    from pendubot_codegen.export import generate
    solver = dataclasses.replace(cfg.solver, backend="osqp", max_iter=4000)
    toml = (tmp_path / "osqp.toml")
    text = (Path(__file__).resolve().parents[1] / "configs" / "paper.toml").read_text()
    toml.write_text(text.replace('backend = "daqp"', 'backend = "osqp"').replace("max_iter = 400", "max_iter = 4000"))
    generate(make_design(dataclasses.replace(cfg, solver=solver)), tmp_path / "gen")
    out = tmp_path / "pil.json"
    rc = main(["pil", "--config", str(toml), "--generated", str(tmp_path / "gen"),
               "--build-dir", str(tmp_path / "pil"), "--cases", "10", "--json", str(out)])
    assert rc == 0, capsys.readouterr().out
    r = json.loads(out.read_text())
    assert r["host"]["max_abs_difference_to_pil"] == 0.0 and r["closed_loop"]["mode_mismatches"] == 0


def ins_floor(r) -> float:
    """The angle step does the full-state step's work and the estimator's on top."""
    return r["instructions"]["swingup"]["median"]
