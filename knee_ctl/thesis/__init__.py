"""The thesis's results: its closed forms, re-derived, and checks of them on our own system.

- :mod:`closed_form`: chapter 4's one-DOF split-rate analysis and the one-link rig's
  identification (4.71–4.85), plain functions of floats in SI units;
- :mod:`one_dof`, :mod:`two_link`: the lockstep cases of chapters 4 and 6–7;
- :mod:`check_chapter4`, :mod:`check_chapter6`, :mod:`check_chapter7`: each figure or
  result against ours;
- :mod:`figures`: the reproductions' plots;
- :mod:`reproduce`: ``knee-ctl reproduce``, the report of every check.
"""
