"""pendubot: the Python side that uses a design (reference controller, plant
simulation, closed loop, plots, CLI; later the ctypes binding of the generated C)."""
