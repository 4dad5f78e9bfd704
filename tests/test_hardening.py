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
    import pendubot.cli as cli
    monkeypatch.setattr(cli, "_generated_lib", lambda d, g, sanitize=False: (lib, "0" * 64))
    assert main(["simulate", "--controller", "c", "--out", str(tmp_path / "s")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "was built for design" in err[0]
