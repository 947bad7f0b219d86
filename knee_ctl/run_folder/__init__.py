"""The run folder: written during and at the end of a run, then read back to open it in a log
viewer, a spreadsheet or a browser.

- ``write``: the telemetry stream, the host-cycle log, the summary and the folder's files;
- ``trace_plot``: the XY trace over the zones, drawn when the run is written;
- ``read``: reads and checks a run folder (``RunFolder``, ``RunFolderError``);
- ``columns``: the unit of every telemetry and host-cycle column;
- ``export_mcap``: ``DIR/export.mcap``, the tables written after the fact (``write_mcap``, ``read_mcap``); the
  run's own log is ``DIR/run.mcap``, recorded during the run (``knee_ctl.recording``), which ``read`` reads first;
- ``export``: ``DIR/telemetry.csv`` and ``DIR/host_cycles.csv`` (``export_csv``);
- ``plots``: the thesis's plots of a run as PNGs in DIR (``plot_run``).

- ``report``: the summary, the plots and the configuration on one page (``write_report``).

The names below are imported on first use, so reading a CSV does not need the MCAP library.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

_HOME = {
    "RunFolder": "read",
    "RunFolderError": "read",
    "check_run_folder": "read",
    "write_mcap": "export_mcap",
    "read_mcap": "export_mcap",
    "export_csv": "export",
    "plot_run": "plots",
}

__all__ = sorted(_HOME)


def __getattr__(name: str) -> Any:
    if name in _HOME:
        return getattr(import_module(f"{__name__}.{_HOME[name]}"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
