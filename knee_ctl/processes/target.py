"""The target process (``python -m knee_ctl.processes.target``): the DSP role with the rig its rig file names.

It opens the DPM, prints one JSON line ``{"ready": ...}`` on stdout, then runs the Rust
fixed-rate loop until the host's STOP command, SIGINT/SIGTERM, or its own time limit, and
prints a final JSON line with the last state. With the material model of cutting, the
workpiece lives in this process (it is the simulated rig's): after the loop has ended, never
during it, the grid as it was at the start and as the run left it goes to ``workpiece.npz``
beside the configuration (``--workpiece``), whose path the final line gives under
``workpiece`` (the host measures the cut from it). Exit codes: 0 done, 2 bad configuration,
3 shared-memory failure.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import Any

from knee_ctl import _native
from knee_ctl.config.scenario import native_world
from knee_ctl.processes import role
from knee_ctl.run_folder.workpiece import FILE_NAME as WORKPIECE_NAME
from knee_ctl.run_folder.workpiece import write_workpiece
from knee_ctl.wire.messages import StateView

log = logging.getLogger(__name__)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="knee_ctl.processes.target", description=__doc__)
    ap.add_argument("--config", required=True, type=Path, help="resolved scenario (scenario.json)")
    ap.add_argument("--prefix", required=True, help="the run's DPM prefix")
    ap.add_argument("--max-s", type=float, default=None, help="stop on its own after this many seconds of target time")
    ap.add_argument("--command-writer", required=True, help="publisher id (hex) of the run's host: commands from any other are refused and counted")
    ap.add_argument("--hand-writer", default="none", help="publisher id (hex) of the live view's hand; none: no mouse hand")
    ap.add_argument("--handpiece-writer", default="none", help="publisher id (hex) of the run's handpiece process; none: no handpiece")
    ap.add_argument("--workpiece", type=Path, default=None, help=f"where the material model's workpiece goes after the loop (default: {WORKPIECE_NAME} beside --config)")
    role.add_config_sha256(ap)
    args = ap.parse_args(argv)
    from knee_ctl.log import configure

    configure("knee-ctl target")  # the level the command line chose, inherited
    resolved = role.read_config(args.config, args.config_sha256)
    try:
        target = _native.Target(native_world(resolved), args.prefix, args.command_writer, args.hand_writer, args.handpiece_writer)
    except (_native.ConfigError, ValueError) as e:
        print(json.dumps({"error": str(e)}), flush=True)
        return 2
    except _native.DpmError as e:
        print(json.dumps({"error": str(e)}), flush=True)
        return 3
    # The workpiece as the run starts (a copy, before the loop: nothing is read during it).
    start = target.workpiece()
    print(json.dumps({"ready": args.prefix}), flush=True)
    max_ticks = None if args.max_s is None else int(args.max_s / resolved.rates.ts2_s)
    rt = resolved.realtime
    try:
        report: dict[str, Any] = target.run(
            spin_us=rt.spin_us,
            max_ticks=max_ticks,
            fifo_priority=rt.target_fifo_priority,
            cpu=rt.target_cpu,
            lock_memory=rt.lock_memory,
        )
    except _native.DpmError as e:
        print(json.dumps({"error": str(e)}), flush=True)
        return 3
    for w in report["realtime"]["warnings"]:
        log.warning("%s", w)
    workpiece = _write_workpiece(target, start, args.workpiece or args.config.parent / WORKPIECE_NAME)
    s = StateView(report["final_state"])
    print(
        json.dumps(
            {
                "final_tick": s.tick,
                "safe_cause": s.safe_cause,
                "overruns": report["overruns"],
                "hands": {"accepted": report["hands_accepted"], "rejected": report["hands_rejected"]},
                "handpiece": {"accepted": report["handpiece_accepted"], "rejected": report["handpiece_rejected"]},
                # Refused by the gates (not the run's writers), and the host's commands lost unseen.
                "intake": {k: report[k] for k in ("foreign_commands", "commands_lost", "foreign_hands", "foreign_handpiece")},
                "timing_us": report["timing"],
                # The faults the rig reported: how many, the first (tick, what), and deactivate's.
                "rig_faults": report["rig_faults"],
                "realtime": report["realtime"],
                # The material model's workpiece.npz (or why it could not be written), after the loop.
                **workpiece,
                # The signal that stopped the loop, if one did: the launcher tells a stop it asked
                # for from one it did not by it.
                "signal": report["stop_signal"],
            }
        ),
        flush=True,
    )
    return 0


def _write_workpiece(target: Any, start: dict[str, Any] | None, path: Path) -> dict[str, Any]:
    """The workpiece at the run's start and end to `path`, once the loop has ended: the final
    line's ``workpiece`` (its path) or ``workpiece_error``; nothing without a workpiece."""
    if start is None:
        return {}
    try:
        write_workpiece(path, start, target.workpiece())
    except (OSError, ValueError) as e:
        print(f"knee-ctl target: the workpiece could not be written to {path}: {e}", file=sys.stderr, flush=True)
        return {"workpiece": None, "workpiece_error": f"{path}: {e}"}
    return {"workpiece": str(path)}


if __name__ == "__main__":
    sys.exit(main())
