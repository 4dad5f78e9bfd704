"""System identification of the pendubot from a rig's data (issue 12).

    excitation  torque signals (multisine, PRBS) within the torque and rate bounds, the
                arm's gentle PD, the safety box, and the simulated experiment (CSV)
    data        the CSV loader and validator (t, q1, q2, u): bad data is a ConfigError
    estimator   gray-box multiple-shooting least squares on eqs. (4)-(5) with friction
    mapping     the identifiable set (theta1..theta5, b1, b2, c1, c2) back to Table 1
    report      what identify prints, its JSON, its figure, the updated configuration TOML
"""
