"""Editing a configuration file's text, keeping its comments: for the tools that write
a variant of a configuration (the recipe's oracle, the benchmarks' candidates, the
identified configuration) rather than a new one."""
from __future__ import annotations

import re

from .config import ConfigError

#: a `key = value  # comment` line: (indent, key, " = ", value, spaces, comment)
KEY_LINE = re.compile(r"^(\s*)([A-Za-z0-9_]+)(\s*=\s*)([^#\n]*?)(\s*)(#.*)?$")
#: a `[section]` header; not a continued matrix row such as `[0.0, 1.0],` (which also
#: starts with "[" and would otherwise end the section before the keys after a matrix)
SECTION_LINE = re.compile(r"^\s*\[\s*([A-Za-z0-9_.\-]+)\s*\]\s*(#.*)?$")


def toml_value(v) -> str:
    """A Python number, bool, string or list of numbers as a TOML value."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(float(v)) if isinstance(v, float) else str(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(toml_value(e) for e in v) + "]"
    raise TypeError(f"{v!r} has no TOML form here")


def set_keys(text: str, section: str, values: dict, note: str | None = None) -> str:
    """`text` with each key of `values` set in [section] (keys whose value stands on one
    line); its comment kept, or replaced by `# note`. A key with no line there is an
    error naming it."""
    out, cur, seen = [], None, set()
    for ln in text.splitlines():
        sec = SECTION_LINE.match(ln)
        if sec:
            cur = sec.group(1)
        m = KEY_LINE.match(ln)
        if cur == section and m and m.group(2) in values and m.group(2) not in seen:
            k = m.group(2)
            seen.add(k)
            comment = f"# {note}" if note else (m.group(6) or "")
            ln = f"{m.group(1)}{k}{m.group(3)}{toml_value(values[k])}" + (f"  {comment}" if comment else "")
        out.append(ln)
    missing = set(values) - seen
    if missing:
        raise ConfigError(f"the configuration's [{section}] has no {', '.join(sorted(missing))} line")
    return "\n".join(out) + "\n"
