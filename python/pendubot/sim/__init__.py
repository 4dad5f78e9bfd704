"""Stage: closed-loop simulation, campaigns of imperfect rigs, and their figures."""
