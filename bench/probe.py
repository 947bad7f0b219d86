"""The arm's registration touches, measured (docs/registration.md, "Touches made by the arm"):
a scenario's registration made by the rig's probing hand, each captured centre's signed
distance from the true bone's offset surface (the rig's voxels at the true pose, which only the
simulator has), the simulated seconds the touches took and the wall time they cost.

    python -m bench.probe [--scenario knee_ctl/scenarios/register_tibia.toml]"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def measure(scenario: Path) -> dict[str, Any]:
    from knee_ctl.config.scenario import load
    from knee_ctl.processes import lockstep
    from knee_ctl.registration import probing
    from knee_ctl.registration.study import KEPT_M
    from knee_ctl.registration.surface import Surface

    res = load(scenario, None)
    if res.registration is None or res.registration.touches != "arm":
        raise SystemExit(f'{scenario}: needs [registration] touches = "arm"')
    kept: dict[str, Any] = {}
    made = probing.touch_by_arm

    def keep(*args: Any, **kw: Any) -> probing.Touched:
        kept["touched"] = made(*args, **kw)
        return kept["touched"]

    probing.touch_by_arm = keep  # the lockstep imports it when it registers
    try:
        registered: dict[str, Any] = {}
        t0 = time.perf_counter()
        lockstep.simulate(res, res.rates.ts1_s, registered=registered)
        wall = time.perf_counter() - t0
    finally:
        probing.touch_by_arm = made
    got = kept["touched"]
    w = lockstep.LockstepWorld(res).workpiece_start
    assert w is not None
    truth = Surface.from_grid(w["materials"], w["origin_m"], float(w["voxel_m"]), below_top_m=KEPT_M)  # type: ignore[arg-type]
    _, signed = truth.closest(got.centres_m[got.met], res.registration.probe_radius_m)
    s = registered["outcome"].summary
    return {
        "touches": len(got.met),
        "captured": int(got.met.sum()),
        "signed_um": {"min": round(float(signed.min()) * 1e6, 1), "median": round(float(np.median(signed)) * 1e6, 1), "max": round(float(signed.max()) * 1e6, 1)},
        "abs_p95_um": round(float(np.percentile(np.abs(signed), 95)) * 1e6, 1),
        "touch_s": round(got.seconds, 2),
        "wall_s": round(wall, 1),
        "registration": {k: s[k] for k in ("passed", "fit_rms_mm", "checkpoint_mm", "tre_max_mm", "tre_rms_mm", "missed", "capture_force_n", "moving_force_max_n") if k in s},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", type=Path, default=ROOT / "knee_ctl" / "scenarios" / "register_tibia.toml")
    print(json.dumps(measure(ap.parse_args().scenario), indent=2))


if __name__ == "__main__":
    main()
