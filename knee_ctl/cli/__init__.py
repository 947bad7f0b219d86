"""The ``knee-ctl`` command line, one module per command group.

- :mod:`main`: the parser, ``run``, ``sim``, ``layout``, ``reproduce`` and the rest of the
  core commands;
- :mod:`run_folder`: ``export``, ``plot`` and ``report`` on a finished run folder;
- :mod:`tools`: ``calibrate`` and ``sweep``.
"""
