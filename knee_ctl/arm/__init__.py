"""The arm's model, as the host knows it: a leaf room that config, the strategies and control read.

- :mod:`kinematics`: forward and inverse kinematics and the Jacobian (6.1, 6.2, 6.4);
- :mod:`dynamics`: the host's model of the arm for the decoupling feed-forward (5.32);
- :mod:`rig_model`: the rig as its driver describes it, typed (one schema, checked against the Rust side).
"""
