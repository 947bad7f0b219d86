//! The fixed-rate target loop over the DPM: the [`Driver`] on a
//! [`RealtimeClock`], with the DPM ports as its link. The schedule is the [`Ticker`]'s: a tick
//! that overruns skips the deadlines it missed (counted).

use crate::drive::driver::{Beat, Clock, Driver, NoProbe, RigFaults};
use crate::drive::timing::{apply_realtime, stop_requested, LoopTiming, RealtimeGranted, RealtimeSetup, Ticker};
use crate::tick::limits::REALTIME_TICKS_PER_HOST_MIN;
use crate::wire::layout::{SafeCause, State};
use crate::wire::ports::{IntakeCounts, TargetPorts, WorkpieceCounts};
use knee_hal::Rig;

pub use crate::drive::timing::{install_stop_signals, stop_signal};

pub struct RealtimeOptions {
    /// Spin this long before each deadline instead of sleeping, ns.
    pub spin_ns: i64,
    /// Stop on its own after this many ticks (a safety net when the host never stops it).
    pub max_ticks: Option<u64>,
    /// The real-time service to ask for before the loop starts.
    pub setup: RealtimeSetup,
}

/// Absolute deadlines every Ts2 on CLOCK_MONOTONIC (the [`Ticker`]), with the loop's timing
/// recorded in `timing`. A tick asks the run to stop on SIGINT/SIGTERM or at `max_tick`.
pub struct RealtimeClock<'t> {
    ticker: Ticker,
    ts2_s: f64,
    first_tick: u64,
    max_tick: Option<u64>,
    timing: &'t mut LoopTiming,
    first: bool,
    woke_ns: i64,
    compute_s: f64,
}

impl<'t> RealtimeClock<'t> {
    /// Starts one period from now, numbering ticks from `first_tick`.
    pub fn new(ts2_s: f64, spin_ns: i64, first_tick: u64, timing: &'t mut LoopTiming) -> RealtimeClock<'t> {
        let ticker = Ticker::new((ts2_s * 1e9).round() as i64, spin_ns);
        RealtimeClock { ticker, ts2_s, first_tick, max_tick: None, timing, first: true, woke_ns: 0, compute_s: 0.0 }
    }

    /// Asks the run to stop at tick `max_tick`.
    pub fn stop_at(mut self, max_tick: Option<u64>) -> RealtimeClock<'t> {
        self.max_tick = max_tick;
        self
    }

    /// Deadlines skipped so far.
    pub fn overruns(&self) -> u64 {
        self.ticker.overruns
    }
}

impl Clock for RealtimeClock<'_> {
    #[inline]
    fn wait(&mut self) -> Beat {
        let wake = self.ticker.wait();
        self.timing.record_wake(&wake, self.first);
        self.woke_ns = wake.woke_ns;
        let tick = self.first_tick + wake.tick;
        Beat {
            tick,
            period_s: if self.first { self.ts2_s } else { wake.period_ns as f64 * 1e-9 },
            lateness_s: wake.lateness_ns as f64 * 1e-9,
            compute_s: self.compute_s,
            overruns: self.ticker.overruns,
            stop: stop_requested() || self.max_tick.is_some_and(|m| tick >= m),
        }
    }

    #[inline]
    fn done(&mut self) {
        let compute_ns = self.ticker.done(self.woke_ns);
        self.timing.record_compute(compute_ns);
        self.compute_s = compute_ns as f64 * 1e-9;
        self.first = false;
    }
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
    /// Samples refused by the ports' gates (not the run's writers).
    pub intake: IntakeCounts,
    /// The host's commands lost before a tick read them ([`crate::tick::core::TargetCore::commands_lost`]).
    pub commands_lost: u64,
    /// The faults the rig reported.
    pub rig_faults: RigFaults,
    /// What the OS granted of [`RealtimeOptions::setup`], with a warning for each refusal.
    pub granted: RealtimeGranted,
    /// The workpiece's changes sent to the readers (all zero without a workpiece).
    pub workpiece: WorkpieceCounts,
}

impl RunReport {
    /// The report for the host (without the final state, which goes as a state row):
    /// `timing` (µs distributions), `overruns`, `hands_accepted`, `hands_rejected`,
    /// `handpiece_accepted`, `handpiece_rejected`, the gates' `foreign_commands`,
    /// `foreign_hands`, `foreign_handpiece`, `commands_lost` and `realtime` (what was granted).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "timing": self.timing.to_json(),
            "overruns": self.overruns,
            "hands_accepted": self.hands_accepted,
            "hands_rejected": self.hands_rejected,
            "handpiece_accepted": self.handpiece_accepted,
            "handpiece_rejected": self.handpiece_rejected,
            "foreign_commands": self.intake.foreign_commands,
            "commands_lost": self.commands_lost,
            "foreign_hands": self.intake.foreign_hands,
            "foreign_handpiece": self.intake.foreign_handpiece,
            "realtime": self.granted.to_json(),
            "workpiece_feed": {"samples": self.workpiece.samples, "blocks": self.workpiece.blocks, "errors": self.workpiece.errors, "first_error": self.workpiece.first_error},
            "rig_faults": {
                "count": self.rig_faults.count,
                "first": self.rig_faults.first.map(|(tick, f)| serde_json::json!({"tick": tick, "fault": f.describe(), "cause": SafeCause::NAMES[SafeCause::of_rig(&f) as usize]})),
                "deactivate": self.rig_faults.deactivate.map(|f| f.describe()),
            },
        })
    }
}

/// Asks for `opts.setup` (each refusal becomes a warning in the report), then runs the loop
/// until the host's STOP command, a signal, or `max_ticks`.
/// Each tick it also takes the newest valid handpiece sample into the target's own interlock,
/// and hands the rig the newest valid hand sample, if any (a real rig ignores it).
pub fn run<R: Rig>(driver: &mut Driver<R>, ports: &TargetPorts, opts: &RealtimeOptions) -> Result<RunReport, String> {
    let cfg = driver.core().config();
    if cfg.ticks_per_host < REALTIME_TICKS_PER_HOST_MIN {
        // Ts2 = Ts1 (Fig. 6.11's study) is for the lockstep simulation only: it goes unstable.
        return Err(format!(
            "ticks_per_host = {}: a real-time run needs at least {REALTIME_TICKS_PER_HOST_MIN} (Ts2 < Ts1; Ts2 = Ts1 is lockstep-only, Fig. 6.11)",
            cfg.ticks_per_host
        ));
    }
    let granted = apply_realtime(&opts.setup);
    let mut timing = LoopTiming::default();
    let mut clock = RealtimeClock::new(cfg.ts2_s, opts.spin_ns, driver.next_tick(), &mut timing).stop_at(opts.max_ticks);
    let run = driver.run(&mut clock, &mut &*ports, &mut NoProbe, None);
    driver.deactivate(); // the final tick did; a failed run did not reach one
    let final_state = run?;
    // What the last samples did not carry, now the loop has ended; paced so that a reader
    // polling every few tens of ms keeps its buffer.
    while ports.feed_workpiece(driver.rig_mut(), &final_state, true) {
        std::thread::sleep(core::time::Duration::from_millis(2));
    }
    let workpiece = ports.workpiece_counts();
    let overruns = clock.overruns();
    let (hands_accepted, hands_rejected) = driver.hand_counts();
    let (handpiece_accepted, handpiece_rejected) = driver.handpiece_counts();
    let (intake, commands_lost) = (ports.intake_counts(), driver.core().commands_lost());
    let rig_faults = driver.rig_faults();
    Ok(RunReport {
        final_state,
        timing,
        overruns,
        hands_accepted,
        hands_rejected,
        handpiece_accepted,
        handpiece_rejected,
        intake,
        commands_lost,
        rig_faults,
        granted,
        workpiece,
    })
}
