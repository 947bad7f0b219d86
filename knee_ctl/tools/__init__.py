"""Offline tools of knee-ctl: scenario sweeps, identification, and a Python reference of the
sampled inner loop's stability (the Rust crate ``knee-stability``). The force sensor's
calibration (Appendix B, ``knee-ctl calibrate``) is a room below: :mod:`knee_ctl.calibration`.

- :mod:`knee_ctl.tools.sweep`: a grid of lockstep scenarios in parallel (processes or Dask);
- :mod:`knee_ctl.tools.stability_reference`: the sampled PD loop's closed-loop matrix and eigenvalues;
- :mod:`knee_ctl.tools.identify`: a joint's J, B and Coulomb friction from step responses;
- :mod:`knee_ctl.tools.stability_map`: ``knee-ctl stability`` (Rust, ``knee_stability``).
"""
