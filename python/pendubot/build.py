"""Drive CMake on a generated folder (the edge where Python meets the C build)."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from pendubot_codegen.config import ConfigError

#: the repository root holds CMakeLists.txt and runtime_c/
SOURCE_DIR = Path(__file__).resolve().parents[2]


class BuildError(RuntimeError):
    pass


def build(generated: Path, build_dir: Path | None = None, sanitize: bool = False) -> Path:
    """Configure and build; return the path of the shared library."""
    generated = Path(generated).resolve()
    if not (generated / "pdb_data.h").is_file():
        raise ConfigError(f"--generated = {str(generated)!r}: no pdb_data.h there "
                          "(run `pendubot generate --out DIR` first)")
    if not (SOURCE_DIR / "CMakeLists.txt").is_file():
        raise BuildError(f"CMakeLists.txt not found in {SOURCE_DIR}: build from a checkout "
                         "of the repository (pip install -e .)")
    if shutil.which("cmake") is None:
        raise BuildError("cmake not found: install it (apt-get install cmake)")
    if build_dir is None:
        build_dir = SOURCE_DIR / "build" / (generated.name + ("-san" if sanitize else ""))
    build_dir = Path(build_dir).resolve()
    cfg = ["cmake", "-S", str(SOURCE_DIR), "-B", str(build_dir),
           f"-DPDB_GENERATED_DIR={generated}", "-DCMAKE_BUILD_TYPE=Release",
           f"-DPDB_SANITIZE={'ON' if sanitize else 'OFF'}"]
    for cmd in (cfg, ["cmake", "--build", str(build_dir), "-j2"]):
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode != 0:
            raise BuildError(f"{' '.join(cmd[:2])} failed:\n{p.stdout[-4000:]}\n{p.stderr[-4000:]}")
    return build_dir / "libpdb.so"
