"""Generation is deterministic: regenerating the default configuration reproduces generated/."""
import filecmp
import subprocess
import sys
from pathlib import Path

from pendubot_codegen.config import load_config
from pendubot_codegen.design import make_design
from pendubot_codegen.export import c_float, generate

REPO = Path(__file__).resolve().parents[1]


def _tree(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())


def test_regeneration_is_byte_identical(tmp_path):
    """`pendubot generate` in a fresh process (as a user runs it: the numerical libraries'
    code path pinned before numpy loads, pendubot_codegen/_reproducible.py; this process
    imported numpy first)."""
    out = subprocess.run([sys.executable, "-c", "import sys; from pendubot.cli import main; "
                          "sys.exit(main(['generate', '--out', sys.argv[1]]))", str(tmp_path)],
                         capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "note:" not in out.stderr, out.stderr
    committed = REPO / "generated"
    assert _tree(tmp_path) == _tree(committed)
    differ = [f for f in _tree(committed) if not filecmp.cmp(committed / f, tmp_path / f, shallow=False)]
    assert differ == [], f"regenerate with `pendubot generate` and commit: {differ}"


def test_c_literals_round_trip():
    for v in (0.1, -1.5707963267948966, 1e-300, 2.0, 123456789.0, 5e-324):
        assert float(c_float(v)) == v


def test_no_timestamps_or_paths(tmp_path):
    generate(make_design(load_config()), tmp_path)
    for f in _tree(tmp_path):
        text = (tmp_path / f).read_text(errors="replace")
        assert str(tmp_path) not in text and str(REPO) not in text, f
        assert " on Sat " not in text and " 2026" not in text, f


def _c_arrays(text: str) -> dict:
    """name -> values of every `const double PDB_X[...] = {...};` in a C file."""
    import re
    out = {}
    for name, body in re.findall(r"const double PDB_(\w+)\[[^\]]*\] = \{(.*?)\};", text, re.S):
        out[name] = [float(v) for v in body.replace("\n", " ").split(",") if v.strip()]
    return out


def test_generated_data_reads_back_as_the_design_exactly(design):
    """Every number in pdb_data.c, parsed back, is the Design's own, bit for bit;
    DAQP's least-distance rows are the normalized rows of A R^-1."""
    import numpy as np
    arrays = _c_arrays((REPO / "generated" / "pdb_data.c").read_text())
    expect = {"K": design.K, "P4": design.P[:4, :4], "LX": design.Lx, "LU": design.Lu,
              "LO": design.lo, "HI": design.hi, "AQP": design.Aqp}
    for name, a in expect.items():
        assert arrays[name] == list(np.asarray(a, float).ravel()), name
    M = np.array(arrays["DAQP_M"]).reshape(design.n_rows, design.N)
    scaling = np.array(arrays["DAQP_SCALING"])
    rinvd = np.array(arrays["DAQP_RINVD"])
    np.testing.assert_allclose(np.linalg.norm(M, axis=1), 1.0, rtol=1e-14)
    np.testing.assert_allclose(rinvd, 1 / np.sqrt(2 * design.s), rtol=1e-15)
    np.testing.assert_allclose(M / scaling[:, None] / rinvd[None, :], design.Aqp, rtol=1e-13, atol=1e-15)
    header = (REPO / "generated" / "pdb_data.h").read_text()
    assert f"#define PDB_N_ROWS {design.n_rows}" in header and "#define PDB_QP_BACKEND_DAQP 1" in header
