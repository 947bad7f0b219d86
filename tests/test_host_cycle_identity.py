"""The host cycle's commands stay bit-identical when its code is made faster: digests of the
command vectors the interpreter sends on fixed states, and of a wall run's telemetry in
lockstep, against those of the straightforward code they were taken from. A change that moves
any bit of any command (an order of summation, a normal renormalised once more) fails here;
one that changes behaviour on purpose must say so and take new digests
(``python tests/test_host_cycle_identity.py``)."""

from __future__ import annotations

import hashlib
import math
from dataclasses import replace
from importlib import resources

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from knee_ctl import _native
from knee_ctl.config import scenario
from knee_ctl.constraint import ClosedVolume, PolarTable, Query
from knee_ctl.control.build import build_interpreter
from knee_ctl.processes.lockstep import simulate
from knee_ctl.run_folder.write import HOST_COLUMNS
from knee_ctl.wire.messages import COL, STATE_COLUMNS, StateView

#: sha256 of the command vectors, per case (the cases below). Each command carries the DPM's
#: layout version, so they are taken again when it changes (last: layout 6).
DIGESTS = {
    "wall-circle": "e619842a00eb90b62a05c09f0d4832044e23bfc810793239d22c19f389344936",
    "wall-plateau": "6c5bbfc7d0369b2f0374b09a1cac246b4077ca59b0d86d0fb92edf06a04cc708",
    "wall-scenario": "49e8575d37ac7662e1a52529a5634caf920749accd84dcddd66fc48777aa6f26",
    "implicit-joint-circle": "b12211de6d46f9aaa450eb471f00fbe6ee714fa6a078e3231abdc32ab57c0287",
    "damping-plateau-wall": "b5d44dc73d8a6a579c512ac1ac6b1a23bc694d5fe98b406858541ed9b6b6c4e3",
    "lockstep-wall": "bb0c469ab0c6d37316a3b399a0ad4d11dd41ac5efdd151ad883f246a390fcb8f",
}
N_STATES = 600


def _shipped(name: str) -> str:
    return str(resources.files("knee_ctl").joinpath("scenarios", f"{name}.toml"))


def _cases() -> dict[str, scenario.Resolved]:
    none = {"hand": {"model": "none"}}
    return {
        "wall-circle": scenario.with_strategy("wall", overrides=none),
        "wall-plateau": scenario.with_strategy("wall", _shipped("plateau"), none),
        "wall-scenario": scenario.load(_shipped("wall"), none),
        "implicit-joint-circle": scenario.with_strategy("implicit-joint", overrides=none),
        "damping-plateau-wall": scenario.with_strategy("damping", _shipped("plateau"), {**none, "wall": {"enabled": True}}),
    }


def _states(interp, n: int) -> list[StateView]:
    """States on spokes through all three zones, moving in random directions, a third of them
    with the wall pushing (the law's view of zone II on the wall)."""
    rng = np.random.default_rng(11)
    c = interp.constraint
    cx, cy = c.monitor_region()["centre_m"]
    r_out = c.radii(0.0, 0.0)[1]
    z0, z1 = c.z_low, c.z_high
    out = []
    for i in range(n):
        a = rng.uniform(0, 2 * math.pi)
        r = rng.uniform(0.0, 1.15) * r_out
        z = rng.uniform(z0 - 0.002, z1 + 0.002) if i % 5 == 0 else 0.5 * (z0 + z1)
        q = interp.arm.inverse((cx + r * math.cos(a), cy + r * math.sin(a), z), elbow=1.0)
        row = np.zeros(len(STATE_COLUMNS))
        row[COL["q0"] : COL["q0"] + 3] = q
        row[COL["dq0"] : COL["dq0"] + 3] = rng.normal(0, 0.2, 3)
        row[COL["force_n0"] : COL["force_n0"] + 3] = rng.normal(0, 5.0, 3)
        row[COL["wall_force_n"]] = -1.0 if i % 3 == 0 else 0.0
        row[COL["layout_version"]] = _native.LAYOUT_VERSION
        out.append(StateView(row))
    return out


def _digest(rows: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(rows, dtype=np.float64).tobytes()).hexdigest()


def _commands(resolved: scenario.Resolved) -> str:
    interp = build_interpreter(resolved)
    return _digest(np.array([interp.update(s, 0.005 * i).to_vector() for i, s in enumerate(_states(interp, N_STATES))]))


def _lockstep() -> str:
    r = scenario.load(_shipped("wall"))
    tel, host, _ = simulate(r, 0.5)
    # Everything but the clocks' readings (the tick's period, lateness and compute, the host's).
    keep = [i for i, c in enumerate(STATE_COLUMNS) if c not in ("period_s", "lateness_s", "compute_s")]
    host_keep = [i for i, c in enumerate(HOST_COLUMNS) if c != "compute_s"]
    return _digest(np.concatenate((tel[:, keep].ravel(), host[:, host_keep].ravel())))


def _all() -> dict[str, str]:
    out = {name: _commands(r) for name, r in _cases().items()}
    out["lockstep-wall"] = _lockstep()
    return out


@pytest.mark.parametrize("case", sorted(set(DIGESTS) - {"lockstep-wall"}))
def test_the_commands_on_fixed_states_are_bit_identical(case):
    assert _commands(_cases()[case]) == DIGESTS[case], f"{case}: the host cycle's commands changed"


def test_a_wall_runs_telemetry_in_lockstep_is_bit_identical():
    assert _lockstep() == DIGESTS["lockstep-wall"], "the wall run's telemetry or host log changed"


if __name__ == "__main__":
    for k, v in _all().items():
        print(f'    "{k}": "{v}",')


def _volumes() -> dict[str, ClosedVolume]:
    """A prism (one table), slices of two tables (interpolated between), and the kidney's
    multi-intersection rows (5.1.1 note 1)."""
    t = np.linspace(0, 2 * math.pi, 24, endpoint=False)
    small = PolarTable.from_points(np.column_stack((0.02 * np.cos(t), 0.015 * np.sin(t))), (0.0, 0.0), 0.004)
    large = PolarTable.from_points(np.column_stack((0.03 * np.cos(t), 0.025 * np.sin(t) + 0.002 * np.cos(3 * t))), (0.0, 0.0), 0.004)
    kidney = build_interpreter(scenario.load(_shipped("kidney"), {"hand": {"model": "none"}})).constraint
    assert isinstance(kidney, ClosedVolume) and kidney.multi
    return {
        "prism": ClosedVolume.prism(large.outer_curve[::8] * 0.9, (0.0, 0.0), 0.004, (-0.02, 0.02)),
        "slices": ClosedVolume([(-0.02, small), (0.0, large), (0.02, small)], 0.004),
        "kidney": kidney,
    }


VOLUMES = _volumes()


@settings(max_examples=300, deadline=None)
@given(
    name=st.sampled_from(sorted(VOLUMES)),
    a=st.floats(0.0, 2 * math.pi),
    r=st.floats(0.0, 1.3),
    z=st.floats(-1.2, 1.2),
)
def test_the_bends_boundary_sample_is_the_querys_distance_and_normal(name, a, r, z):
    """The closed volume's short form for the wall's bend gives its query's distance and
    normal to the bit, in all three zones, through the floor and ceiling and between slices;
    and its Query, built past the dataclass's __init__, is the one __init__ builds."""
    v = VOLUMES[name]
    cx, cy = v.centre
    span = v.monitor_region()["radius_m"]
    x, y, zz = cx + r * span * math.cos(a), cy + r * span * math.sin(a), 0.5 * (v.z_low + v.z_high) + z * 0.5 * (v.z_high - v.z_low)
    q = v.query(x, y, zz)
    assert v.boundary_sample(x, y, zz) == (q.distance_m, q.normal)
    assert q == Query(q.zone, q.depth, q.distance_m, q.normal, q.boundary_point, q.radial_point, q.desired_point)
    assert replace(q, zone=3).zone == 3 and q.desired_point is None
