"""Which optional extra a missing module comes with, so that a command that needs one says so.

A headless controller install (``pip install knee-ctl``) runs, simulates and records; meshes,
plots, completion and the Dask cluster are extras (pyproject.toml's optional-dependencies).
"""

from __future__ import annotations

#: The top-level module each extra brings, by the name Python imports it as.
MODULE_EXTRA = {
    "trimesh": "mesh",
    "rtree": "mesh",
    "igl": "mesh",
    "skimage": "mesh",
    "platformdirs": "mesh",
    "matplotlib": "plots",
    "argcomplete": "completion",
    "dask": "cluster",
    "distributed": "cluster",
}


def missing(e: ModuleNotFoundError, what: str = "") -> str:
    """One line for `what` (a file, "this scenario"; nothing: the command the caller names)
    failing on a module not installed: the extra to install, or the package itself when it is
    not an extra's."""
    top = (e.name or "").split(".")[0]
    extra = MODULE_EXTRA.get(top)
    who = f"{what} needs" if what else "needs"
    if extra is None:
        return f"{who} the Python module {top!r}, which is not installed (reinstall knee-ctl, or pip install {top})"
    return f"{who} the [{extra}] extra ({top} is not installed): pip install 'knee-ctl[{extra}]'"
