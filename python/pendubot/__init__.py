"""pendubot: the Python side that uses a design, grouped by pipeline stage.

    reference/  the Python reference controller (swing-up, supervisor, MPC, QP solvers)
    sim/        closed-loop simulation, campaigns of imperfect rigs, figures
    cside/      the generated C from Python: build, ctypes binding, verify, bench
    target/     the real-time target, its UDP plant and packets, Cortex-M PIL
    ident/      system identification from a rig's data
    cli.py      the `pendubot` command, a thin shell over the stages: its parser and dispatch;
                each command's glue is beside its stage (*_command.py, */command.py)
    command_common.py  what the commands' glue shares (design, option checks, generated folder)
"""

import pendubot_codegen._reproducible  # noqa: E402,F401  (before numpy: one code path)
