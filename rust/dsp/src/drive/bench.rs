//! Benchmark loops (run by `knee-ctl bench`, never by the tests): the machine's timing floor,
//! a cyclictest-style clock_nanosleep loop, interleaved in blocks with the target's own loop
//! so both see the same machine.

use crate::tick::core::TargetCore;
use crate::drive::cycle::{run_tick, TelemetryBuilder};
use crate::wire::ports::TargetPorts;
use crate::wire::layout::Command;
use crate::drive::timing::{now_ns, sleep_until_ns, LoopTiming, Ticker};
use knee_hal::Rig;

/// The floor: sleep to each absolute deadline with clock_nanosleep, note how late it woke.
/// A wake-up past the next deadline skips it (counted), as the target's loop does.
pub fn floor_block(period_ns: i64, ticks: u64, timing: &mut LoopTiming) -> u64 {
    let mut deadline = now_ns() + period_ns;
    let mut last = deadline - period_ns;
    let mut missed = 0;
    for i in 0..ticks {
        sleep_until_ns(deadline);
        let now = now_ns();
        timing.lateness.saturating_record((now - deadline).max(1) as u64);
        if i > 0 {
            timing.period.saturating_record((now - last).max(1) as u64);
        }
        last = now;
        deadline += period_ns;
        if now > deadline {
            let m = (now - deadline) / period_ns + 1;
            missed += m as u64;
            deadline += m * period_ns;
        }
    }
    missed
}

/// The target's loop for `ticks` ticks — rig, command intake, law, DPM publishing — with a
/// synthetic host that offers `cmd` (with a new sequence number) every host period. The rig's
/// world runs on from `rig_first_tick`, one tick per tick run, across blocks.
#[allow(clippy::too_many_arguments)]
pub fn knee_block<R: Rig>(core: &mut TargetCore, rig: &mut R, ports: &TargetPorts, cmd: &mut Command, first_tick: u64, rig_first_tick: u64, ticks: u64, spin_ns: i64, timing: &mut LoopTiming) -> Result<u64, String> {
    let ts2_s = core.config().ts2_s;
    let k = core.config().ticks_per_host as u64;
    let mut ticker = Ticker::new((ts2_s * 1e9).round() as i64, spin_ns);
    let mut telemetry = TelemetryBuilder::default();
    let mut result = Ok(());
    let mut done = 0;
    while done < ticks {
        let wake = ticker.wait();
        timing.record_wake(&wake, done == 0);
        let tick = first_tick + wake.tick;
        let time_s = tick as f64 * ts2_s;
        let rig_time_s = (rig_first_tick + done) as f64 * ts2_s;
        let state = run_tick(core, rig, tick, time_s, rig_time_s, |core| {
            if wake.tick % k == 1 {
                cmd.seq += 1;
                cmd.state_tick = tick - 1;
                let _ = core.offer(cmd, tick, time_s);
            }
        });
        if let Err(e) = ports.publish_state(&state) {
            result = Err(e);
        }
        telemetry.push(&state, |b| {
            if let Err(e) = ports.publish_telemetry(b) {
                result = Err(e);
            }
        });
        if wake.tick % k == 0 {
            if let Err(e) = ports.wake_host() {
                result = Err(e);
            }
        }
        let compute = ticker.done(wake.woke_ns);
        timing.record_compute(compute);
        done += 1;
    }
    result.map(|_| ticker.overruns)
}
