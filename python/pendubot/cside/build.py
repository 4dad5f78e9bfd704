"""Drive CMake on a generated folder (the edge where Python meets the C build)."""
from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

from pendubot_codegen.config import ConfigError

def source_dir() -> Path:
    """The checkout holding CMakeLists.txt and runtime_c/: the one this package was
    installed from in editable mode, else the current directory."""
    for cand in (Path(__file__).resolve().parents[3], Path.cwd()):
        if (cand / "CMakeLists.txt").is_file() and (cand / "runtime_c").is_dir():
            return cand
    raise BuildError(f"the C sources (CMakeLists.txt, runtime_c/) are neither beside the installed "
                     f"package (a non-editable install) nor in {Path.cwd()}: run this command "
                     "from the repository's top folder (its libraries are built in build/ there), "
                     "or install with `pip install -e .` to find them from anywhere")


class BuildError(RuntimeError):
    pass


def default_build_name(generated: Path, src: Path) -> str:
    """build/<name> for the repository's own generated/, else build/<name>-<8 hex of
    its absolute path>: two folders called the same never share a build."""
    import hashlib
    generated = Path(generated).resolve()
    if generated == (src / "generated").resolve():
        return generated.name
    return f"{generated.name}-{hashlib.sha256(str(generated).encode()).hexdigest()[:8]}"


def build(generated: Path, build_dir: Path | None = None, sanitize: bool = False) -> Path:
    """Configure and build; return the path of the shared library (libpdb.so; the
    static libpdb.a, pdb_selftest, pdb_replay and pendubot_target beside it)."""
    from pendubot_codegen.contract import check_generated
    generated = Path(generated).resolve()
    if not (generated / "pdb_data.h").is_file():
        raise ConfigError(f"--generated = {str(generated)!r}: no pdb_data.h there "
                          "(run `pendubot generate --out DIR` first)")
    # every file as generated (MANIFEST.sha256), design.json whole and its hash its content's
    check_generated(generated)
    src = source_dir()
    if shutil.which("cmake") is None:
        raise BuildError("cmake not found: install it (apt-get install cmake)")
    if build_dir is None:
        build_dir = src / "build" / (default_build_name(generated, src) + ("-san" if sanitize else ""))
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
