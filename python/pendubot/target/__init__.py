"""Stage: the embedded targets (real-time executable, UDP plant and packets, Cortex-M PIL)."""
