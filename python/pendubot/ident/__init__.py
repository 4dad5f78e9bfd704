"""System identification of the pendubot from a rig's data (issue 12).

    excitation  torque signals (multisine, PRBS) within the torque and rate bounds, the
                arm's gentle PD, the safety box, the law sample by sample (Player) and
                the simulated experiment (CSV)
    excite_c    the experiment as C data for pendubot_target (pdb_excite_data.c), checked
    data        the CSV loader and validator (t, q1, q2, u): bad data is a ConfigError
    estimator   gray-box multiple-shooting least squares on eqs. (4)-(5) with friction and
                an actuator offset
    mapping     the identifiable set (theta1..theta5, b1, b2, c1, c2, offset) back to Table 1
    report      what identify prints, its JSON, its figure, the updated configuration TOML
    recipe      the mismatched-rig recipe's texts (benchmarks/recipe_mismatch.py)
    command     `pendubot excite` and `pendubot identify`: their options checked, then run
"""
