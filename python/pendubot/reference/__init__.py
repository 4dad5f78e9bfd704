"""Stage: the reference controller in Python (swing-up, supervisor, balancing MPC and its QP)."""
