"""pendubot_codegen: configuration, CasADi model, controller design and C export.

Pipeline (each stage a pure function, files only at the edges):
    load_config(path) -> Config -> build_model(plant) -> Model
    make_design(Config) -> Design -> export (generated/)
"""
from . import _reproducible  # noqa: F401  (before numpy: the numerical libraries' code path)
from .config import Config, ConfigError, load_config, default_config_path  # noqa: F401
