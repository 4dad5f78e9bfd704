"""Issue 13's findings 2, 3, 5, 6 and 7: the tooling's faults and bad inputs that an
independent review got through (finding 1: test_hardening_reference.py; finding 4:
test_config_fuzz.py; finding 8: test_target.py's plausibility and freshness tests)."""
from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from pendubot.cli import main
from pendubot.cside.build import build
from pendubot.cside.cbinding import CController, StaleLibraryError
from pendubot_codegen.config import ConfigError
from pendubot_codegen.contract import MANIFEST, GeneratedFolderError, check_generated
from pendubot_codegen.model import X_MID

REPO = Path(__file__).resolve().parents[1]
GEN = REPO / "generated"


def _copy(tmp_path) -> Path:
    gen = tmp_path / "generated"
    shutil.copytree(GEN, gen)
    return gen


def _edit(path: Path, pattern: str, repl: str) -> None:
    text = path.read_text()
    new, n = re.subn(pattern, repl, text, count=1, flags=re.M)
    assert n == 1, pattern
    path.write_text(new)


# --- finding 5: a generated folder changed after `pendubot generate` -----------------

def _tamper_gain(gen):
    _edit(gen / "pdb_data.c", r"(const double PDB_K\[[^\]]*\] = \{\s*)(-?)(\d)", r"\g<1>\g<2>9")


def _tamper_u_max(gen):
    _edit(gen / "pdb_data.h", r"^(#define PDB_U_MAX) .*$", r"\1 10.0")


def _tamper_g(gen):
    _edit(gen / "pdb_model.c", r"9\.8100000000000005e\+00|9\.81\b", "9.71")


def _tamper_design_json_keep_hash(gen):
    body = json.loads((gen / "design.json").read_text())
    body["s"] = body["s"] * 1.01
    (gen / "design.json").write_text(json.dumps(body, sort_keys=True, indent=1) + "\n")


TAMPER = {"pdb_data.c": _tamper_gain, "pdb_data.h": _tamper_u_max, "pdb_model.c": _tamper_g,
          "design.json": _tamper_design_json_keep_hash}


def test_the_committed_folder_has_a_manifest_that_checks():
    assert (GEN / MANIFEST).is_file()
    names = [line.split("  ", 1)[1] for line in (GEN / MANIFEST).read_text().splitlines()]
    assert names == sorted(names) and "design.json" in names and "pdb_data.c" in names
    check_generated(GEN)


@pytest.mark.parametrize("name", list(TAMPER))
def test_tampering_is_reported_naming_the_file(tmp_path, capsys, name):
    gen = _copy(tmp_path)
    TAMPER[name](gen)
    with pytest.raises(GeneratedFolderError, match=re.escape(name) + ".*tampered"):
        build(gen, tmp_path / "build")
    for argv in (["build", "--generated", str(gen)],
                 ["simulate", "--controller", "c", "--generated", str(gen), "--out", str(tmp_path / "s")],
                 ["target", "run", "--generated", str(gen), "--out", str(tmp_path / "t")],
                 ["pil", "--generated", str(gen), "--cases", "1"]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and name in err[0] and "tampered" in err[0], (argv, err)


def test_the_binding_checks_the_folder(tmp_path):
    lib = build(GEN, tmp_path / "build")
    h = json.loads((GEN / "design.json").read_text())["hash"]
    CController(lib, generated=GEN)
    gen = _copy(tmp_path)
    _tamper_u_max(gen)
    with pytest.raises(GeneratedFolderError, match="pdb_data.h"):
        CController(lib, h, generated=gen)


def test_missing_and_extra_files_are_named(tmp_path):
    gen = _copy(tmp_path)
    (gen / "pdb_extra.c").write_text("int x;\n")
    with pytest.raises(GeneratedFolderError, match="pdb_extra.c: not written"):
        check_generated(gen)
    (gen / "pdb_extra.c").unlink()
    (gen / "pdb_model.h").unlink()
    with pytest.raises(GeneratedFolderError, match="pdb_model.h: missing"):
        check_generated(gen)


# --- finding 6: a damaged design.json; a library of another design ---------------------

@pytest.mark.parametrize("damage", ["empty", "truncated"])
def test_damaged_design_json_is_one_line_exit_2(tmp_path, capsys, damage):
    gen = _copy(tmp_path)
    p = gen / "design.json"
    p.write_text("" if damage == "empty" else p.read_text()[:1000])
    for argv in (["build", "--generated", str(gen)],
                 ["simulate", "--controller", "c", "--generated", str(gen), "--out", str(tmp_path / "s")],
                 ["verify", "--generated", str(gen), "--no-sanitizers", "--states", "10"],
                 ["bench", "--generated", str(gen), "--out", str(tmp_path / "b")],
                 ["target", "run", "--generated", str(gen), "--out", str(tmp_path / "t")]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "design.json" in err[0], (argv, err)
        assert "Traceback" not in err[0]


def test_library_design_mismatch_exits_2(tmp_path, capsys, monkeypatch):
    lib = build(GEN, tmp_path / "build")
    with pytest.raises(StaleLibraryError):
        CController(lib, "0" * 64)
    assert issubclass(StaleLibraryError, ConfigError) and issubclass(StaleLibraryError, RuntimeError)
    import pendubot.command_common as common
    monkeypatch.setattr(common, "generated_lib", lambda d, g, sanitize=False: (lib, "0" * 64))
    assert main(["simulate", "--controller", "c", "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "was built for design" in err[0]


# --- finding 3: plant and CLI options --------------------------------------------------

@pytest.mark.parametrize("plant_args,what", [
    (["--cmd-timeout-ms", "nan"], "--cmd-timeout-ms = nan"),
    (["--cmd-timeout-ms", "inf"], "--cmd-timeout-ms = inf"),
    (["--seed", "-1"], "--seed = -1"),
    (["--x0", "nan,0,0,0"], "--x0 = [nan"),
    (["--x0", "1,2"], "--x0"),
    (["--seq-window", "0"], "--seq-window = 0"),
])
def test_bad_plant_options_are_one_line_exit_2(tmp_path, capsys, plant_args, what):
    argv = ["target", "run", "--driver", "udp", "--out", str(tmp_path)]
    argv += [f"--plant-arg={a}" for a in plant_args]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and what in err[0], err


@pytest.mark.parametrize("argv,what", [
    (["simulate", "--touch-q2", "nan"], "--touch-q2 = nan"),
    (["simulate", "--touch-dq2", "inf"], "--touch-dq2 = inf"),
    (["simulate", "--duration", "1e300"], "--duration = 1e+300"),
    (["verify", "--seed", "-1"], "--seed = -1"),
    (["bench", "--seed", "-1"], "--seed = -1"),
    (["target", "run", "--duration", "inf"], "--duration = inf"),
])
def test_bad_cli_numbers_are_one_line_exit_2(tmp_path, capsys, argv, what):
    assert main(argv + ["--out" if argv[0] != "verify" else "--json", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and what in err[0], err
    assert not (tmp_path / "o" / "metrics.json").exists()


# --- finding 2: the UDP plant serves its target only -----------------------------------

@pytest.fixture
def plant(tmp_path):
    """A udp plant process on a free port: (port, stats path, process)."""
    import subprocess
    import sys
    import time
    from pendubot.target.run import free_udp_port
    port = free_udp_port()
    stats = tmp_path / "stats.json"
    proc = subprocess.Popen([sys.executable, "-m", "pendubot.target.udp_plant", "--port", str(port),
                             "--stats", str(stats), "--idle-exit", "1.0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    time.sleep(0.8)
    yield port, stats, proc
    if proc.poll() is None:
        proc.kill()
    proc.communicate()


def _sock():
    import socket
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(0.5)
    return s


def _ask(sock, port, data):
    import socket
    sock.sendto(data, ("127.0.0.1", port))
    try:
        return sock.recvfrom(256)[0]
    except socket.timeout:
        return None


def test_udp_plant_binds_to_its_target_and_bounds_what_it_accepts(plant):
    import time
    from pendubot.target import packets
    port, stats_path, proc = plant
    target, stray = _sock(), _sock()
    y0 = packets.decode_sensor(_ask(target, port, packets.encode_actuator(packets.HELLO_SEQ, 0.0)))
    assert y0 is not None and y0[0] == 0
    # a stray sender's command is neither applied nor answered
    assert _ask(stray, port, packets.encode_actuator(0, 5.0)) is None
    # a far jump and the hello's sequence number used as a command are refused at once
    t0 = time.monotonic()
    assert _ask(target, port, packets.encode_actuator(200_000, 0.0)) is None
    assert _ask(target, port, packets.encode_actuator(0xFFFFFFFE, 0.0)) is None
    assert time.monotonic() - t0 < 3.0
    # the target's own command, out of bounds, is clipped and answered
    r = packets.decode_sensor(_ask(target, port, packets.encode_actuator(0, 5.0)))
    assert r is not None and r[0] == 1
    # a small gap is still made up
    r = packets.decode_sensor(_ask(target, port, packets.encode_actuator(5, 0.0)))
    assert r is not None and r[0] == 6
    proc.wait(timeout=10)
    st = json.loads(stats_path.read_text())
    assert st["foreign"] == 1 and st["jumps"] == 2 and st["clipped"] == 1
    assert st["commands"] == 2 and st["made_up"] == 4 and st["samples"] == 6
    assert st["last_command"] == 0.0


# --- finding 7: the smaller things -----------------------------------------------------

def _swing_traj():
    from types import SimpleNamespace
    import numpy as np
    n = 300
    t = np.arange(n + 1) * 0.01
    q2 = np.append(np.linspace(0, 3 * np.pi, n), 3 * np.pi)   # ends at pi + 2 pi: upright, unwrapped
    x = np.column_stack([np.full(n + 1, -np.pi / 2), np.zeros(n + 1), q2, np.zeros(n + 1)])
    mode = np.array([0] * 150 + [1] * 150)
    return SimpleNamespace(t=t, x=x, u=np.zeros(n), mode=mode)


def test_fig6_wraps_q2_and_has_a_legend():
    import numpy as np
    from pendubot.sim.plots import fig6_figure, wrap_q2
    assert wrap_q2(np.pi) == pytest.approx(np.pi) and wrap_q2(-np.pi) == pytest.approx(np.pi)
    assert wrap_q2(3 * np.pi) == pytest.approx(np.pi) and wrap_q2(0.0) == 0.0
    fig = fig6_figure(_swing_traj(), X_MID)
    ax0, ax2 = fig.axes[0], fig.axes[2]
    texts = [t.get_text() for t in ax0.get_legend().get_texts()]
    assert any("swing-up" in t for t in texts) and any("q_2^*" in t for t in texts)
    y = ax2.lines[0].get_ydata()
    assert y[-1] == pytest.approx(np.pi) and y.min() >= -np.pi / 2 and y.max() < 3 * np.pi / 2
    assert "wrapped" in ax2.get_ylabel()


def test_fig5_has_a_scale_and_says_darker_is_later():
    from pendubot.sim.plots import fig5_figure
    from pendubot_codegen.config import load_config
    fig = fig5_figure(_swing_traj(), load_config().plant)
    assert "darker = later" in fig._suptitle.get_text()
    assert any(t.get_text() == "0.1 m" for t in fig.axes[0].texts)


def test_build_outside_the_repository_names_the_right_remedy(tmp_path, monkeypatch):
    import pendubot.cside.build as B
    monkeypatch.setattr(B, "__file__", str(tmp_path / "site" / "pendubot" / "cside" / "build.py"))
    monkeypatch.chdir(tmp_path)
    with pytest.raises(B.BuildError) as e:
        B.source_dir()
    msg = str(e.value)
    assert "pip install -e" in msg and "from the repository's top folder" in msg
    assert "`pendubot build`" not in msg


def test_pip_install_keeps_out_of_cmakes_build_folder(tmp_path):
    """setuptools builds in .setuptools-build/ (setup.cfg), not in CMake's build/."""
    import subprocess
    import sys
    files = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"], cwd=REPO, capture_output=True, text=True).stdout.split()
    if not files:
        pytest.skip("not a git checkout")
    src = tmp_path / "src"
    for f in files:
        if f.startswith("generated/"):
            continue
        (src / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / f, src / f)
    p = subprocess.run([sys.executable, "-m", "pip", "wheel", ".", "--no-deps", "-q", "-w",
                        str(tmp_path / "wheel")], cwd=src, capture_output=True, text=True, timeout=300)
    if p.returncode != 0 and "setuptools" in p.stderr and "No matching distribution" in p.stderr:
        pytest.skip("no package index for setuptools here")
    assert p.returncode == 0, p.stderr[-2000:]
    assert not (src / "build").exists()
    assert (src / ".setuptools-build").is_dir()


def test_readme_gives_run_times_as_ranges():
    text = (REPO / "README.md").read_text()
    assert "about four minutes" not in text and "about three minutes" not in text
