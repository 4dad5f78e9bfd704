"""Drive CMake on a generated folder (the edge where Python meets the C build)."""
from __future__ import annotations

import contextlib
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
    return build_folder(generated, build_dir, sanitize) / "libpdb.so"


def build_folder(generated: Path, build_dir: Path | None = None, sanitize: bool = False,
                 defines=(), suffix: str = "", target: str | None = None) -> Path:
    """Check `generated`, configure it with CMake (and -D`defines`) into build_dir
    (default build/<name><suffix>[-san]), build everything or one `target`; the folder."""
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
        build_dir = src / "build" / (default_build_name(generated, src) + suffix + ("-san" if sanitize else ""))
    build_dir = Path(build_dir).resolve()
    cfg = ["cmake", "-S", str(src), "-B", str(build_dir),
           f"-DPDB_GENERATED_DIR={generated}", "-DCMAKE_BUILD_TYPE=Release",
           f"-DPDB_SANITIZE={'ON' if sanitize else 'OFF'}", *(f"-D{d}" for d in defines)]
    configure_and_build(cfg, build_dir, target)
    return build_dir


def configure_and_build(configure: list[str], build_dir: Path, target: str | None = None) -> None:
    """Run a CMake configure command, then the build (of everything, or of `target`); a
    failure says what CMake said."""
    with _locked(build_dir):
        for cmd in (configure, ["cmake", "--build", str(build_dir), "-j2",
                                *(["--target", target] if target else [])]):
            p = subprocess.run(cmd, capture_output=True, text=True)
            if p.returncode != 0:
                raise BuildError(f"{' '.join(cmd[:2])} failed:\n{p.stdout[-4000:]}\n{p.stderr[-4000:]}")


@contextlib.contextmanager
def _locked(build_dir: Path):
    """One CMake at a time in a build folder: two processes building the same generated folder
    (parallel tests, two commands at once) would otherwise configure it over each other. An
    exclusive flock on build_dir.lock beside it; where there is no fcntl, no lock."""
    try:
        import fcntl
    except ImportError:
        yield
        return
    build_dir.parent.mkdir(parents=True, exist_ok=True)
    with open(build_dir.parent / (build_dir.name + ".lock"), "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
