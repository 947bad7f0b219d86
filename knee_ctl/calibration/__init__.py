"""Calibration of the rig from measurements: the force sensor's coefficients by Appendix B's
procedure (:mod:`force_sensor`, `knee-ctl calibrate`). Below the tools and the reproductions, which
both use it.
"""
