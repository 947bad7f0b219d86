"""Offline tools of knee-ctl: force-sensor calibration (Appendix B), scenario sweeps, and a
Python reference of the sampled inner loop's stability (the Rust crate ``knee-stability``).

- :mod:`knee_ctl.tools.calibrate`: fit eqs. B.1–B.6 to (force, ADC) tables; a rig file's
  ``[io.force]``;
- :mod:`knee_ctl.tools.sweep`: a grid of lockstep scenarios in parallel (processes or Dask);
- :mod:`knee_ctl.tools.stability_reference`: the sampled PD loop's closed-loop matrix and eigenvalues;
- :mod:`knee_ctl.tools.identify`: a joint's J, B and Coulomb friction from step responses;
- :mod:`knee_ctl.tools.stability_map`: ``knee-ctl stability`` (Rust, ``knee_stability``).
"""
