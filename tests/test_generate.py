"""Generation is deterministic: regenerating the default configuration reproduces generated/."""
import filecmp
from pathlib import Path

from pendubot_codegen.config import load_config
from pendubot_codegen.design import make_design
from pendubot_codegen.export import c_float, generate

REPO = Path(__file__).resolve().parents[1]


def _tree(root: Path) -> list[str]:
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file())


def test_regeneration_is_byte_identical(tmp_path):
    generate(make_design(load_config()), tmp_path)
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
