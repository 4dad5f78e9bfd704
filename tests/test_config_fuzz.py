"""Finding 4 of issue 13: configurations that gave tracebacks, hung or failed late.

The review's one-line edits of configs/paper.toml each give one line naming a key (exit 2),
and a seeded fuzz of FUZZ_CASES mutations gives, for every case, either a design or a
ConfigError naming a key: no other exception, no hang (a per-case time limit). The CLI is
spawned for a handful only. The counts go into docs/reliability.md:

    python -m pytest -q tests/test_config_fuzz.py -s     (prints the fault classes and counts)
"""
from __future__ import annotations

import dataclasses
import collections
import copy
import math
import re
import signal
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from pendubot_codegen.config import Config, ConfigError, config_from_dict
from pendubot_codegen.design import make_design

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "configs" / "paper.toml"
FUZZ_CASES = 400
FUZZ_SEED = 13
CASE_SECONDS = 60     # a design may try four swing-up plans of 2-5 s each before it gives up
# every section of the configuration (a new one is fuzzed and named without an edit here)
KEY = re.compile(r"\b(" + "|".join(f.name for f in dataclasses.fields(Config) if f.name != "source")
                 + r")\.[A-Za-z_][\w.]*")

# (dotted key, value): the review's edits (Q as the whole matrix)
REVIEW = [
    ("mpc.T", 10.0), ("mpc.T", 1e-12), ("mpc.r", 9223372036854775807),
    ("mpc.integral.weight", 1e308), ("plant.b2", 9223372036854775807),
    ("mpc.Q", [[1e300, 0, 0, 0], [0, 0, 0, 0], [0, 0, 1e300, 0], [0, 0, 0, 0]]),
    ("plant.b1", 1e300), ("mpc.N", 100000), ("mpc.N", 1000000000), ("plant.I2", 1e9),
    ("mpc.u_max", 1e-300), ("solver.max_iter", 3000000000),
    ("simulation.duration", 9223372036854775807), ("simulation.substeps", 9223372036854775807),
]
REVIEW_PAIRS = [{"mpc.r": 1e6, "plant.I1": 1e9}]


def paper() -> dict:
    """The paper's configuration, with one swing-up plan length tried instead of four: a
    plant the fuzz has made impossible to swing up costs one IPOPT run, not four (the
    longer plans are tested in test_plan_compensation.py). Of the ladder only its first
    alternate is kept: the default's second needs a 2 s plan, which one length refuses,
    and the ladder's own cases are in test_plan_ladder.py."""
    raw = tomllib.loads(PAPER.read_text())
    pl = raw["swingup"]["plan"]
    pl["duration_max"] = pl["duration"]
    if "alternates" in pl:
        pl["alternates"] = pl["alternates"][:1]
    return raw


def with_values(raw: dict, edits: dict) -> dict:
    raw = copy.deepcopy(raw)
    for key, value in edits.items():
        *path, last = key.split(".")
        t = raw
        for p in path:
            t = t[p]
        t[last] = value
    return raw


class _Timeout(Exception):
    pass


def _alarm(signum, frame):
    raise _Timeout()


def outcome(raw: dict) -> tuple[str, str]:
    """("ok", "") for a design, ("refused", message) for a ConfigError naming a key, else
    ("BUG", what happened): a traceback of another kind, a refusal naming no key, a hang."""
    old = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(CASE_SECONDS)
    try:
        make_design(config_from_dict(raw))
        return "ok", ""
    except ConfigError as exc:
        msg = str(exc)
        if "\n" in msg or not KEY.search(msg):
            return "BUG", f"refused without naming a key on one line: {msg!r}"
        return "refused", msg
    except _Timeout:
        return "BUG", f"no answer within {CASE_SECONDS} s"
    except Exception as exc:   # noqa: BLE001 - the point of the fuzz
        return "BUG", f"{type(exc).__name__}: {exc}"
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _leaves(raw, prefix=""):
    for k, v in raw.items():
        if isinstance(v, dict):
            yield from _leaves(v, prefix + k + ".")
        else:
            yield prefix + k, v


NASTY = [0, -1, 1e-300, 5e-324, 1e-12, 1e300, 1e308, -1e308, 2**63 - 1, 2**31, 3000000000,
         float("nan"), float("inf"), float("-inf"), "x", True, [], 1e9, 1e6, -0.0]


def mutations(n: int, seed: int):
    """n seeded mutations of the paper's configuration: one to three edits each, a key
    set to a nasty value, scaled by 10^U(-1.5, 1.5) or 10^U(-30, 30), sign-flipped, or a Q entry changed."""
    import random
    rng = random.Random(seed)
    base = paper()
    leaves = list(_leaves(base))
    for i in range(n):
        edits = {}
        for _ in range(rng.choice((1, 1, 2, 3))):
            key, v = rng.choice(leaves)
            kind = rng.random()
            if key == "mpc.Q" and kind < 0.5:
                q = copy.deepcopy(edits.get(key, v))
                a, b = rng.randrange(4), rng.randrange(4)
                q[a][b] = rng.choice(NASTY + [10 ** rng.uniform(-30, 30)])
                edits[key] = q
            elif kind < 0.35:
                edits[key] = rng.choice(NASTY)
            elif kind < 0.6 and isinstance(v, (int, float)) and not isinstance(v, bool):
                nv = v * 10 ** rng.uniform(-1.5, 1.5)       # near the paper: the design runs
                edits[key] = max(1, round(nv)) if isinstance(v, int) else nv
            elif kind < 0.85 and isinstance(v, (int, float)) and not isinstance(v, bool):
                nv = v * 10 ** rng.uniform(-30, 30) if v else 10 ** rng.uniform(-30, 30)
                edits[key] = int(nv) if isinstance(v, int) and abs(nv) < 2**70 else nv
            elif isinstance(v, (int, float)) and not isinstance(v, bool):
                edits[key] = -v
            else:
                edits[key] = rng.choice(NASTY)
        yield i, edits


@pytest.mark.parametrize("key,value", REVIEW, ids=[f"{k}={v!r}"[:40] for k, v in REVIEW])
def test_review_edits_are_refused_naming_the_key(key, value):
    kind, msg = outcome(with_values(paper(), {key: value}))
    assert kind == "refused", msg
    assert key in msg, msg


def test_review_pair_is_refused_naming_a_key():
    for edits in REVIEW_PAIRS:
        kind, msg = outcome(with_values(paper(), edits))
        assert kind == "refused" and any(k in msg for k in edits), msg


def run_fuzz(cases, title: str, capsys) -> collections.Counter:
    """Every case's outcome counted (and printed under -s); a bug fails the test."""
    counts = collections.Counter()
    bugs = []
    for i, edits in cases:
        kind, msg = outcome(with_values(paper(), edits))
        counts[kind] += 1
        if kind == "refused":
            counts["refused: " + _fault_class(msg)] += 1
        elif kind == "BUG":
            bugs.append((i, edits, msg))
    with capsys.disabled():
        print(f"\n{title}:")
        for k, v in sorted(counts.items()):
            print(f"  {k:<40} {v}")
    assert not bugs, bugs[:5]
    return counts


def test_config_fuzz(capsys):
    counts = run_fuzz(mutations(FUZZ_CASES, FUZZ_SEED),
                      f"config fuzz, {FUZZ_CASES} mutations (seed {FUZZ_SEED})", capsys)
    assert counts["ok"] + counts["refused"] == FUZZ_CASES


def _fault_class(msg: str) -> str:
    for pat, name in [("design stage", "design stage failed"), ("out of range", "out of range"),
                      ("against the plant's fastest rate", "T against the plant's rates"),
                      ("must be finite", "not finite"), ("not a finite number", "not finite"),
                      ("must be a", "wrong type"), ("unknown key", "unknown key"),
                      ("must not exceed", "outside its sense (sign, order, shape)"),
                      ("strictly inside", "outside its sense (sign, order, shape)"),
                      ("must be", "outside its sense (sign, order, shape)")]:
        if pat in msg:
            return name
    return "other"


@pytest.mark.parametrize("key,value", [("mpc.N", 1000000000), ("mpc.T", 10.0),
                                       ("solver.max_iter", 3000000000), ("plant.I2", 1e9)])
def test_cli_design_exits_2_with_one_line(tmp_path, key, value):
    section, _, name = key.rpartition(".")
    text = re.sub(rf"(?m)^{re.escape(name)}\s*=.*$", f"{name} = {value}", PAPER.read_text(), count=1)
    cfg = tmp_path / "bad.toml"
    cfg.write_text(text)
    p = subprocess.run([sys.executable, "-m", "pendubot.cli", "design", "--config", str(cfg),
                        "--out", str(tmp_path / "out")], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and key in lines[0], p.stderr


IN_RANGE_CASES = 150


def in_range_mutations(n: int, seed: int):
    """n seeded edits of one or two keys to log-uniform values inside their checked
    ranges: the design stages themselves are exercised (and must fail in one line)."""
    import random
    from pendubot_codegen import config as C
    rng = random.Random(seed)
    keys = [k for k in C._RANGES if not k.startswith("simulation")]
    for i in range(n):
        edits = {}
        for _ in range(rng.choice((1, 2))):
            k = rng.choice(keys)
            lo, hi, _ = C._RANGES[k]
            if isinstance(lo, int) and isinstance(hi, int):
                v = int(round(math.exp(rng.uniform(math.log(max(lo, 1)), math.log(hi)))))
            elif hi < 0:
                v = -math.exp(rng.uniform(math.log(-hi), math.log(-lo)))
            else:
                v = math.exp(rng.uniform(math.log(max(lo, 1e-9)), math.log(hi)))
                if lo < 0 and rng.random() < 0.5:
                    v = -v
            edits[k] = v
        yield i, edits


def test_config_fuzz_inside_the_ranges(capsys):
    counts = run_fuzz(in_range_mutations(IN_RANGE_CASES, FUZZ_SEED),
                      f"config fuzz inside the ranges, {IN_RANGE_CASES} cases (seed {FUZZ_SEED})",
                      capsys)
    # most in-range values design; each cross-check between keys refuses some of them
    # (with [recovery]'s rest box inside the plan's start box: 74 of 150 design, seed 13)
    assert counts["ok"] >= 0.4 * IN_RANGE_CASES


def test_a_failing_design_stage_is_one_line_naming_it_and_its_keys(monkeypatch):
    kind, msg = outcome(with_values(paper(), {"mpc.r": 1e3, "mpc.terminal_set.polygon_sides_max": 4}))
    assert kind == "refused" and "design stage 'terminal set' failed" in msg
    assert "mpc.terminal_set.polygon_sides_max" in msg and "\n" not in msg
    import numpy as np
    from pendubot_codegen import lqr

    def broken(*a, **k):
        raise np.linalg.LinAlgError("failed to find a stabilizing solution")
    monkeypatch.setattr(lqr, "solve_discrete_are", broken)
    kind, msg = outcome(paper())
    assert kind == "refused" and "design stage 'LQ (Riccati equation)' failed: LinAlgError" in msg
    assert "mpc.Q, mpc.r, mpc.T" in msg
