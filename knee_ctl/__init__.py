"""knee-ctl: a real-time active-constraint controller for a hand-guided surgical robot.

The host (this package) plays the thesis's PC: it builds the constraint's polar look-up table
and runs the interpreter every Ts1; the target (``knee_ctl._native``, Rust) plays the DSP and
runs the inner law every Ts2. They share only the dual-ported memory (iceoryx2).
"""

from importlib.metadata import version

#: The one source of the version is pyproject.toml's [project] version, as installed.
__version__ = version("knee-ctl")
