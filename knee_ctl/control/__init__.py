"""The host's control cycle (the thesis's PC, 7.1.2): from the newest state to one command.

- :mod:`interpreter`: zones, desired position and velocity, gains (5.2, 5.3, 5.4);
- :mod:`host_cycle`: one cycle as every driver runs it (real time, lockstep, live view).

The arm's model (kinematics, dynamics) is a room below, :mod:`knee_ctl.arm`, as config and the
strategies read it too.
"""
