"""The package's logging: every module logs to ``logging.getLogger("knee_ctl.<module>")``, so
that a program embedding knee_ctl quietens or routes it as it does any library's; the command
line and each process of a run install one handler (``configure``): one line per record on
stderr, ``knee-ctl ROLE: warning: ...``, as the project's messages have always read.

The level the command line chose (-q, -v) reaches the run's processes in ``KNEE_CTL_LOG_LEVEL``.
"""

from __future__ import annotations

import logging
import os
import sys

ROOT = "knee_ctl"
ENV = "KNEE_CTL_LOG_LEVEL"

logging.getLogger(ROOT).addHandler(logging.NullHandler())  # a library logs nothing unless asked


class _Line(logging.Formatter):
    """`prog: level: message` on one line (info without its level: it is the plain output)."""

    def __init__(self, prog: str) -> None:
        super().__init__()
        self.prog = prog

    def format(self, record: logging.LogRecord) -> str:
        text = " ".join(record.getMessage().split("\n"))
        level = "" if logging.DEBUG < record.levelno <= logging.INFO else f"{record.levelname.lower()}: "
        return f"{self.prog}: {level}{text}"


class _Stderr(logging.StreamHandler):
    """stderr as it is at each record (a test or a progress bar may have replaced it)."""

    def emit(self, record: logging.LogRecord) -> None:
        self.stream = sys.stderr
        super().emit(record)


_handler: logging.Handler | None = None


def level_of(verbose: int, quiet: bool) -> int:
    """-q: errors only; default: warnings and notes; -v: each step; -vv: debug."""
    if quiet:
        return logging.ERROR
    return {0: logging.INFO, 1: logging.INFO - 5}.get(verbose, logging.DEBUG)


def configure(prog: str, level: int | None = None) -> None:
    """One stderr handler on the package's logger at `level` (default: the inherited one, or
    INFO); replaces the one an earlier call installed."""
    global _handler
    if level is None:
        try:
            level = int(os.environ.get(ENV, logging.INFO))
        except ValueError:
            level = logging.INFO
    root = logging.getLogger(ROOT)
    if _handler is not None:
        root.removeHandler(_handler)
    _handler = _Stderr()
    _handler.setFormatter(_Line(prog))
    root.addHandler(_handler)
    root.setLevel(level)
    root.propagate = False
    os.environ[ENV] = str(level)  # the run's processes inherit it


def reset() -> None:
    """Undoes :func:`configure`: the package's records go to the root logger again (tests)."""
    global _handler
    root = logging.getLogger(ROOT)
    if _handler is not None:
        root.removeHandler(_handler)
        _handler = None
    root.propagate = True
    root.setLevel(logging.NOTSET)


STEP = logging.INFO - 5
logging.addLevelName(STEP, "STEP")
