"""pendubot: the Python side that uses a design, grouped by pipeline stage.

    reference/  the Python reference controller (swing-up, supervisor, MPC, QP solvers)
    sim/        closed-loop simulation, campaigns of imperfect rigs, figures
    cside/      the generated C from Python: build, ctypes binding, verify, bench
    target/     the real-time target, its UDP plant and packets, Cortex-M PIL
    cli.py      the `pendubot` command, a thin shell over the stages
"""
