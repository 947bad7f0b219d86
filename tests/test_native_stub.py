"""The extension's stub (knee_ctl/_native.pyi) says what the compiled module has: mypy's
stubtest compares every name, signature and class against the runtime."""

from __future__ import annotations

import subprocess
import sys

import pytest


@pytest.mark.slow
def test_the_stub_matches_the_extension():
    r = subprocess.run([sys.executable, "-m", "mypy.stubtest", "knee_ctl._native"], capture_output=True, text=True, timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
