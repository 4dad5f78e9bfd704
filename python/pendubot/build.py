"""Drive CMake on a generated folder (the edge where Python meets the C build)."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from pendubot_codegen.config import ConfigError

def source_dir() -> Path:
    """The checkout holding CMakeLists.txt and runtime_c/: the one this package was
    installed from in editable mode, else the current directory."""
    for cand in (Path(__file__).resolve().parents[2], Path.cwd()):
        if (cand / "CMakeLists.txt").is_file() and (cand / "runtime_c").is_dir():
            return cand
    raise BuildError(f"no CMakeLists.txt with runtime_c/ in {Path.cwd()}: run "
                     "`pendubot build` from the repository's top folder")


class BuildError(RuntimeError):
    pass


def build(generated: Path, build_dir: Path | None = None, sanitize: bool = False) -> Path:
    """Configure and build; return the path of the shared library."""
    generated = Path(generated).resolve()
    if not (generated / "pdb_data.h").is_file():
        raise ConfigError(f"--generated = {str(generated)!r}: no pdb_data.h there "
                          "(run `pendubot generate --out DIR` first)")
    src = source_dir()
    if shutil.which("cmake") is None:
        raise BuildError("cmake not found: install it (apt-get install cmake)")
    if build_dir is None:
        build_dir = src / "build" / (generated.name + ("-san" if sanitize else ""))
    build_dir = Path(build_dir).resolve()
    cfg = ["cmake", "-S", str(src), "-B", str(build_dir),
           f"-DPDB_GENERATED_DIR={generated}", "-DCMAKE_BUILD_TYPE=Release",
           f"-DPDB_SANITIZE={'ON' if sanitize else 'OFF'}"]
    configure_and_build(cfg, build_dir)
    return build_dir / "libpdb.so"


def configure_and_build(configure: list[str], build_dir: Path) -> None:
    """Run a CMake configure command, then the build; a failure says what CMake said."""
    for cmd in (configure, ["cmake", "--build", str(build_dir), "-j2"]):
        p = subprocess.run(cmd, capture_output=True, text=True)
        if p.returncode != 0:
            raise BuildError(f"{' '.join(cmd[:2])} failed:\n{p.stdout[-4000:]}\n{p.stderr[-4000:]}")
