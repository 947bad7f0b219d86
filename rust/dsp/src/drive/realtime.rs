//! The fixed-rate target loop (docs/architecture.md §5) over the DPM. The schedule is the [`Ticker`]'s: a
//! tick that overruns skips the deadlines it missed (counted). A simulated rig advances one
//! tick per tick run: it lives in this process, so it stalls with it (a real robot would not;
//! a real rig ignores the time it is given).

use crate::tick::core::TargetCore;
use crate::drive::cycle::{run_tick, TelemetryBuilder};
use crate::wire::ports::TargetPorts;
use crate::tick::hand_input::HandIntake;
use crate::wire::layout::{state_flags, State};
use crate::drive::timing::{stop_requested, LoopTiming, Ticker};
use knee_hal::{OperatorHook, Rig};

pub use crate::drive::timing::install_stop_signals;

pub struct RealtimeOptions {
    /// Spin this long before each deadline instead of sleeping, ns.
    pub spin_ns: i64,
    /// Stop on its own after this many ticks (a safety net when the host never stops it).
    pub max_ticks: Option<u64>,
}

/// How a run ended.
pub struct RunReport {
    /// The final state (safe, FINAL flag set), published and flushed to the telemetry.
    pub final_state: State,
    pub timing: LoopTiming,
    pub overruns: u64,
    /// Hand samples (the simulated operator's) applied and refused.
    pub hands_accepted: u64,
    pub hands_rejected: u64,
    /// Handpiece samples taken and refused (0, 0 for a run without a handpiece).
    pub handpiece_accepted: u64,
    pub handpiece_rejected: u64,
}

/// Runs the loop until the host's STOP command, a signal, or `max_ticks`.
/// Each tick it also hands the rig the newest valid hand sample, if any (a real rig ignores it).
pub fn run<R: Rig + OperatorHook>(core: &mut TargetCore, rig: &mut R, ports: &TargetPorts, opts: &RealtimeOptions) -> Result<RunReport, String> {
    let ts2_s = core.config().ts2_s;
    let k = core.config().ticks_per_host as u64;
    if k < 2 {
        // Ts2 = Ts1 (Fig. 6.11's study) is for the lockstep simulation only: it goes unstable.
        return Err("ticks_per_host = 1: a real-time run needs Ts2 < Ts1 (Ts2 = Ts1 is lockstep-only, Fig. 6.11)".into());
    }
    let mut ticker = Ticker::new((ts2_s * 1e9).round() as i64, opts.spin_ns);
    let mut timing = LoopTiming::default();
    let mut telemetry = TelemetryBuilder::default();
    let mut compute_s = 0.0;
    let mut last_wake_period: Option<u64> = None;
    let mut failure: Option<String> = None;
    let mut first = true;
    let mut ticks_run: u64 = 0;
    let mut hands = HandIntake::default();
    loop {
        let wake = ticker.wait();
        timing.record_wake(&wake, first);
        let tick = wake.tick;
        let time_s = tick as f64 * ts2_s;
        if stop_requested() || opts.max_ticks.is_some_and(|m| tick >= m) || failure.is_some() {
            core.finish();
        }
        let mut receive_error = None;
        match ports.latest_hand() {
            Ok(Some(h)) => {
                let _ = hands.offer(&h, rig);
            }
            Ok(None) => {}
            Err(e) => receive_error = Some(e),
        }
        // Before the command: a released dead-man outranks whatever the host said (2.4).
        match ports.latest_handpiece() {
            Ok(Some(h)) => {
                let _ = core.offer_handpiece(&h, time_s);
            }
            Ok(None) => {}
            Err(e) => {
                receive_error.get_or_insert(e);
            }
        }
        let rig_time_s = ticks_run as f64 * ts2_s;
        ticks_run += 1;
        let mut state = run_tick(core, rig, tick, time_s, rig_time_s, |core| {
            if let Err(e) = ports.receive_commands(|c| {
                let _ = core.offer(c, tick, time_s);
            }) {
                receive_error.get_or_insert(e);
            }
        });
        state.period_s = if first { ts2_s } else { wake.period_ns as f64 * 1e-9 };
        state.lateness_s = wake.lateness_ns as f64 * 1e-9;
        state.compute_s = compute_s;
        state.overruns = ticker.overruns;
        let final_tick = state.flags & state_flags::FINAL != 0;
        let mut result = receive_error.map_or(Ok(()), Err).and(ports.publish_state(&state));
        let mut send = |b: &_| {
            if let Err(e) = ports.publish_telemetry(b) {
                result = Err(e);
            }
        };
        telemetry.push(&state, &mut send);
        if final_tick {
            telemetry.flush(&mut send);
        }
        let period = tick / k;
        if final_tick || last_wake_period != Some(period) {
            last_wake_period = Some(period);
            if let Err(e) = ports.wake_host() {
                result = Err(e);
            }
        }
        if let Err(e) = result {
            // The DPM failed under us: the robot goes safe on the next tick and the loop ends.
            failure.get_or_insert(e);
        }
        if final_tick {
            return match failure {
                Some(e) => Err(e),
                None => {
                    let (handpiece_accepted, handpiece_rejected) = core.handpiece().map_or((0, 0), |h| (h.accepted, h.rejected));
                    Ok(RunReport {
                        final_state: state,
                        timing,
                        overruns: ticker.overruns,
                        hands_accepted: hands.accepted,
                        hands_rejected: hands.rejected,
                        handpiece_accepted,
                        handpiece_rejected,
                    })
                }
            };
        }
        first = false;
        let compute_ns = ticker.done(wake.woke_ns);
        timing.record_compute(compute_ns);
        compute_s = compute_ns as f64 * 1e-9;
    }
}
