"""Step statuses and fallbacks; the C runtime uses the same numbers (pdb_status_t,
pdb_fallback_t in runtime_c/pdb_controller.h)."""
from __future__ import annotations

import enum


class Status(enum.IntEnum):
    OK = 0
    NONFINITE_MEASUREMENT = 1   # torque ramped toward 0 within the rate bound
    QP_MAX_ITER = 2             # fallback applied
    QP_INFEASIBLE = 3           # fallback applied
    QP_NONFINITE = 4            # fallback applied
    QP_FAILED = 5               # any other solver status; fallback applied


class Fallback(enum.IntEnum):
    NONE = 0
    SHIFTED_TAIL = 1
    SATURATED_LQ = 2
    HOLD_RAMP = 3
