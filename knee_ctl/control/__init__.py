"""The host's control cycle (the thesis's PC, 7.1.2): from the newest state to one command.

- :mod:`interpreter`: zones, desired position and velocity, gains (5.2, 5.3, 5.4);
- :mod:`host_cycle`: one cycle as every driver runs it (real time, lockstep, live view);
- :mod:`kinematics`: forward and inverse kinematics and the Jacobian (6.1, 6.2, 6.4);
- :mod:`dynamics`: the host's model of the arm for the decoupling feed-forward (5.32).
"""
