"""Stage: the generated C seen from Python (build, ctypes binding, verify, bench)."""
