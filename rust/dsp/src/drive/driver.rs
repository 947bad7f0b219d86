//! The one tick driver. [`Driver::step`] is the only place that runs a tick's sequence —
//! side inputs → read the rig → offer the commands → the core's tick → write the rig →
//! publish — and the one caller of the rig's lifecycle (configure and activate when it is
//! made, deactivate after the final tick or when it is dropped), for every way of running:
//! real time ([`crate::drive::realtime`]), lockstep ([`crate::drive::lockstep`]) and the
//! benchmarks ([`crate::drive::bench`]). They differ only
//! in the [`Clock`] (absolute deadlines, or simulated time) and the [`Link`] (the DPM ports, an
//! in-process slot, a synthetic host), so the benchmarks time the code that ships.

use crate::tick::core::TargetCore;
use crate::tick::hand_input::{HandIntake, HandRejection};
use crate::tick::handpiece_input::HandpieceRejection;
use crate::wire::layout::{state_flags, Command, HandInput, HandpieceSample, Rejection, SafeCause, State, TelemetryBlock, LAYOUT_VERSION, TELEMETRY_BLOCK};
use knee_hal::{Rig, RigFault, RigInputs, RigOutputs};

/// One tick as the clock gives it: its index and the clock's own measurements.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Beat {
    /// The tick index: deadlines skipped by overruns included, so target time is tick × Ts2.
    pub tick: u64,
    /// Time since the previous tick began, s.
    pub period_s: f64,
    /// How late the tick began after its deadline, s.
    pub lateness_s: f64,
    /// The previous tick's compute, s.
    pub compute_s: f64,
    /// Deadlines skipped so far.
    pub overruns: u64,
    /// The run must end: this tick is its last (safe, FINAL).
    pub stop: bool,
}

/// Where ticks come from.
pub trait Clock {
    /// Waits for the next tick.
    fn wait(&mut self) -> Beat;
    /// The tick's work is done.
    fn done(&mut self);
}

/// Simulated time: one tick after another, no waiting, every period exactly Ts2.
pub struct SimClock {
    next_tick: u64,
    ts2_s: f64,
}

impl SimClock {
    pub fn new(first_tick: u64, ts2_s: f64) -> SimClock {
        SimClock { next_tick: first_tick, ts2_s }
    }
}

impl Clock for SimClock {
    #[inline]
    fn wait(&mut self) -> Beat {
        Beat { tick: self.next_tick, period_s: self.ts2_s, lateness_s: 0.0, compute_s: 0.0, overruns: 0, stop: false }
    }

    #[inline]
    fn done(&mut self) {
        self.next_tick += 1;
    }
}

/// Where commands and side inputs come from and where states go.
pub trait Link {
    /// The newest hand sample (eq. 5.49's X_E2) since the last tick, unvalidated.
    fn latest_hand(&mut self) -> Result<Option<HandInput>, String>;
    /// The newest handpiece sample since the last tick, unvalidated (none: a link without a
    /// handpiece service).
    #[inline]
    fn latest_handpiece(&mut self) -> Result<Option<HandpieceSample>, String> {
        Ok(None)
    }
    /// Hands every command received since the last tick to `f`, oldest first: `Some` from the
    /// run's host, `None` for one from any other writer (refused and counted by the core).
    fn receive_commands(&mut self, tick: u64, f: impl FnMut(Option<&Command>)) -> Result<(), String>;
    fn publish_state(&mut self, state: &State) -> Result<(), String>;
    fn publish_telemetry(&mut self, block: &TelemetryBlock) -> Result<(), String>;
    /// The host's wake-up, once per host period.
    fn wake_host(&mut self) -> Result<(), String>;
    /// After a tick's work and its compute time are done, before the next deadline: bounded
    /// work that is not the control cycle's (the workpiece's changes for the readers). A
    /// failure here is the link's to count: it never reaches the control cycle.
    #[inline]
    fn between_ticks<R: Rig>(&mut self, _rig: &mut R, _state: &State) {}
}

/// The parts of a tick, in the order [`Driver::step`] runs them.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    /// The side inputs (the handpiece and hand samples).
    Intake,
    /// Reading the rig (a simulated rig advances its physics here).
    Read,
    /// Receiving and validating commands.
    Offer,
    /// The core's tick: emulation, watchdog, monitor, law, DAC.
    Core,
    Write,
    /// State, telemetry and wake-up.
    Publish,
}

impl Part {
    pub const ALL: [Part; 6] = [Part::Intake, Part::Read, Part::Offer, Part::Core, Part::Write, Part::Publish];

    pub fn name(self) -> &'static str {
        match self {
            Part::Intake => "intake",
            Part::Read => "plant",
            Part::Offer => "offer",
            Part::Core => "core",
            Part::Write => "write",
            Part::Publish => "publish",
        }
    }
}

/// Watches a tick's parts (the benchmark's part timer); [`NoProbe`] in every shipped run.
pub trait Probe {
    /// The tick begins.
    #[inline]
    fn begin(&mut self) {}
    /// `part` has just ended.
    #[inline]
    fn lap(&mut self, _part: Part) {}
}

/// Watches nothing (compiles to nothing).
pub struct NoProbe;
impl Probe for NoProbe {}

/// Gathers states into [`TelemetryBlock`]s without allocating.
pub struct TelemetryBuilder {
    block: TelemetryBlock,
}

impl Default for TelemetryBuilder {
    fn default() -> Self {
        TelemetryBuilder { block: TelemetryBlock { layout_version: LAYOUT_VERSION, count: 0, block_seq: 0, states: [State::zeroed(); TELEMETRY_BLOCK] } }
    }
}

impl TelemetryBuilder {
    /// Adds a state; when the block is full, `send` gets it and a new block starts.
    #[inline]
    pub fn push(&mut self, state: &State, send: impl FnOnce(&TelemetryBlock)) {
        self.block.states[self.block.count as usize] = *state;
        self.block.count += 1;
        if self.block.count as usize == TELEMETRY_BLOCK {
            self.flush(send);
        }
    }

    /// Sends a partial block (the end of a run).
    pub fn flush(&mut self, send: impl FnOnce(&TelemetryBlock)) {
        if self.block.count > 0 {
            send(&self.block);
            self.block.count = 0;
            self.block.block_seq += 1;
        }
    }
}

/// Keeps the first error of a tick.
#[inline]
fn note(first: &mut Option<String>, r: Result<(), String>) {
    if let Err(e) = r {
        first.get_or_insert(e);
    }
}

/// The target with its rig: the core, the telemetry it gathers and its side inputs.
pub struct Driver<R: Rig> {
    core: TargetCore,
    rig: R,
    telemetry: TelemetryBuilder,
    hands: HandIntake,
    /// Ticks run: the simulated rig's own clock. When the process stalls, the target's clock
    /// (deadlines) moves on, but the simulated world, which lives in the same process, cannot
    /// have moved; it advances one tick per tick run (a real rig ignores the time it is given).
    ticks_run: u64,
    next_tick: u64,
    last_wake_period: Option<u64>,
    /// The DPM failed: the robot goes safe on the next tick and the run ends.
    failure: Option<String>,
    /// The last inputs the rig gave: a tick whose read fails runs on them, in the safe state.
    last_inputs: RigInputs,
    rig_faults: RigFaults,
    /// Between activate and deactivate.
    active: bool,
}

/// The faults the rig reported in a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RigFaults {
    /// Reads and writes that returned a fault.
    pub count: u64,
    /// The first, and the tick it came at.
    pub first: Option<(u64, RigFault)>,
    /// `deactivate` reported a fault (the rig was left as safe as it could be).
    pub deactivate: Option<RigFault>,
}

impl<R: Rig> Driver<R> {
    /// The target over `rig`: configures the rig, checks that the core converts with the
    /// rig's own I/O scales, and activates it. The rig is braked and unpowered until the host
    /// arms the target; a rig that fails to configure or activate is deactivated and refused.
    pub fn new(core: TargetCore, mut rig: R) -> Result<Driver<R>, String> {
        if core.config().io != *rig.io() {
            return Err("rig: the target's I/O scales are not the rig's; build the target's configuration with TargetConfig::for_rig".into());
        }
        let lifecycle = |r: Result<(), RigFault>, what: &str| r.map_err(|f| format!("rig: {what} failed: {}", f.describe()));
        lifecycle(rig.configure(), "configure")?;
        if let Err(e) = lifecycle(rig.activate(), "activate") {
            let _ = rig.deactivate();
            return Err(e);
        }
        Ok(Driver {
            core,
            rig,
            telemetry: TelemetryBuilder::default(),
            hands: HandIntake::default(),
            ticks_run: 0,
            next_tick: 0,
            last_wake_period: None,
            failure: None,
            last_inputs: RigInputs::default(),
            rig_faults: RigFaults::default(),
            active: true,
        })
    }

    /// The faults the rig reported so far.
    pub fn rig_faults(&self) -> RigFaults {
        self.rig_faults
    }

    /// Brakes on, amplifiers off (once; the final tick and dropping the driver call it).
    pub fn deactivate(&mut self) {
        if self.active {
            self.active = false;
            if let Err(f) = self.rig.deactivate() {
                self.rig_faults.deactivate = Some(f);
            }
        }
    }

    #[inline]
    fn rig_fault(&mut self, tick: u64, fault: RigFault) -> SafeCause {
        let cause = SafeCause::of_rig(&fault);
        self.core.rig_fault(cause);
        self.rig_faults.count += 1;
        self.rig_faults.first.get_or_insert((tick, fault));
        cause
    }

    pub fn core(&self) -> &TargetCore {
        &self.core
    }

    pub fn rig(&self) -> &R {
        &self.rig
    }

    /// The rig, for the work a link does between ticks and after the run.
    pub fn rig_mut(&mut self) -> &mut R {
        &mut self.rig
    }

    /// The index after the last tick run (where a new clock starts).
    pub fn next_tick(&self) -> u64 {
        self.next_tick
    }

    /// Hand samples applied and refused.
    pub fn hand_counts(&self) -> (u64, u64) {
        (self.hands.accepted, self.hands.rejected)
    }

    /// Makes the next tick the run's last: safe state, FINAL flag.
    pub fn finish(&mut self) {
        self.core.finish();
    }

    /// A hand sample through the target's checks; an invalid one changes nothing.
    #[inline]
    pub fn offer_hand(&mut self, h: &HandInput) -> Result<(), HandRejection> {
        let rig = &mut self.rig;
        self.hands.offer(h, |a| rig.set_operator_hand(a))
    }

    /// A handpiece sample received at target time `time_s`, through the target's checks.
    #[inline]
    pub fn offer_handpiece(&mut self, h: &HandpieceSample, time_s: f64) -> Result<(), HandpieceRejection> {
        self.core.offer_handpiece(h, time_s)
    }

    /// Handpiece samples taken and refused (0, 0 for a run without a handpiece).
    pub fn handpiece_counts(&self) -> (u64, u64) {
        self.core.handpiece().map_or((0, 0), |h| (h.accepted, h.rejected))
    }

    /// The side inputs of a tick at `time_s`, before the rig is read and before the commands:
    /// each is validated, and a refused one is counted and ignored. The handpiece's sample
    /// goes to the core's interlock (a released dead-man outranks whatever the host said,
    /// 2.4); the hand's to the rig (a real rig ignores it).
    #[inline]
    fn take_side_inputs<L: Link>(&mut self, link: &mut L, time_s: f64) -> Result<(), String> {
        if let Some(h) = link.latest_handpiece()? {
            let _ = self.offer_handpiece(&h, time_s);
        }
        if let Some(h) = link.latest_hand()? {
            let _ = self.offer_hand(&h);
        }
        Ok(())
    }

    /// One tick at `beat`. Allocates nothing (unless the link does).
    #[inline]
    pub fn step<L: Link, P: Probe>(&mut self, beat: &Beat, link: &mut L, probe: &mut P) -> State {
        probe.begin();
        let ts2_s = self.core.config().ts2_s;
        if beat.stop || self.failure.is_some() {
            self.core.finish();
        }
        let (tick, time_s) = (beat.tick, beat.tick as f64 * ts2_s);
        let rig_time_s = self.ticks_run as f64 * ts2_s;
        self.ticks_run += 1;
        self.next_tick = tick + 1;
        let mut error = None;
        note(&mut error, self.take_side_inputs(link, time_s));
        probe.lap(Part::Intake);
        let inputs = match self.rig.read(rig_time_s) {
            Ok(inputs) => {
                self.core.rig_ok();
                self.last_inputs = inputs;
                inputs
            }
            // The tick runs on the last inputs, already in the safe state: its outputs are safe.
            Err(fault) => {
                self.rig_fault(tick, fault);
                self.last_inputs
            }
        };
        probe.lap(Part::Read);
        let core = &mut self.core;
        note(
            &mut error,
            link.receive_commands(tick, |c| match c {
                Some(c) => {
                    let _ = core.offer(c, tick, time_s);
                }
                None => core.refuse(Rejection::ForeignPublisher),
            }),
        );
        probe.lap(Part::Offer);
        let (outputs, mut state) = self.core.tick(&inputs, tick, time_s);
        probe.lap(Part::Core);
        // The outputs reach the rig the computation delay after its read (a fraction of a tick).
        let write_s = rig_time_s + self.core.config().compute_delay_ticks * ts2_s;
        if let Err(fault) = self.rig.write(write_s, &outputs) {
            // Safe in this same tick: the state says so, and the rig is told at once.
            let cause = self.rig_fault(tick, fault);
            if self.rig.write(write_s, &RigOutputs::SAFE).is_err() {
                self.rig_faults.count += 1;
            }
            state.flags = (state.flags | state_flags::SAFE | state_flags::BRAKE_ON) & !(state_flags::SERVO_ON | state_flags::CUTTER_ON);
            state.safe_cause = self.core.safe_cause() as u32;
            state.dac_codes = RigOutputs::SAFE.dac_codes;
            state.effort = [0.0; knee_hal::JOINTS];
            debug_assert!(self.core.is_safe() && cause as u32 != 0);
        }
        probe.lap(Part::Write);
        state.period_s = beat.period_s;
        state.lateness_s = beat.lateness_s;
        state.compute_s = beat.compute_s;
        state.overruns = beat.overruns;
        let final_tick = state.flags & state_flags::FINAL != 0;
        note(&mut error, link.publish_state(&state));
        let mut send = |b: &TelemetryBlock| note(&mut error, link.publish_telemetry(b));
        self.telemetry.push(&state, &mut send);
        if final_tick {
            self.telemetry.flush(&mut send);
        }
        // The host's wake-up: at the first tick of each host period, and at the last tick.
        let period = self.core.config().host_period_of(tick);
        if final_tick || self.last_wake_period != Some(period) {
            self.last_wake_period = Some(period);
            note(&mut error, link.wake_host());
        }
        if let Some(e) = error {
            self.failure.get_or_insert(e);
        }
        if final_tick {
            self.deactivate();
        }
        probe.lap(Part::Publish);
        state
    }

    /// Runs ticks on `clock` until the run's final tick or, with `ticks`, until that many
    /// have run. Returns the last state, or the DPM failure that ended the run (after its
    /// final, safe tick).
    pub fn run<C: Clock, L: Link, P: Probe>(&mut self, clock: &mut C, link: &mut L, probe: &mut P, ticks: Option<u64>) -> Result<State, String> {
        let mut last = None;
        let mut n = 0;
        while ticks.is_none_or(|t| n < t) {
            let beat = clock.wait();
            let state = self.step(&beat, link, probe);
            clock.done();
            link.between_ticks(&mut self.rig, &state);
            n += 1;
            last = Some(state);
            if state.flags & state_flags::FINAL != 0 {
                break;
            }
        }
        match self.failure.take() {
            Some(e) => Err(e),
            None => last.ok_or_else(|| "no tick was run (ticks = 0)".into()),
        }
    }
}

/// Every way out of a run leaves the rig braked and unpowered.
impl<R: Rig> Drop for Driver<R> {
    fn drop(&mut self) {
        if self.active {
            self.active = false;
            let _ = self.rig.deactivate();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tick::config::TargetConfig;
    use crate::tick::core::tests::{arm_command, config};
    use knee_hal::{HandAnchor, IoConfig};
    use std::cell::RefCell;
    use std::rc::Rc;

    /// A rig that notes the times it is read at, the hands it is given and its lifecycle,
    /// and fails a read or a write at the ticks it is told to.
    struct NoteRig {
        io: IoConfig,
        reads_s: Vec<f64>,
        writes_s: Vec<f64>,
        written: Vec<RigOutputs>,
        hands: Vec<HandAnchor>,
        lifecycle: Rc<RefCell<Vec<&'static str>>>,
        fail_read_at: Option<usize>,
        fail_write_at: Option<usize>,
    }
    impl Default for NoteRig {
        fn default() -> Self {
            NoteRig {
                io: config().io,
                reads_s: vec![],
                writes_s: vec![],
                written: vec![],
                hands: vec![],
                lifecycle: Rc::default(),
                fail_read_at: None,
                fail_write_at: None,
            }
        }
    }
    impl Rig for NoteRig {
        fn io(&self) -> &IoConfig {
            &self.io
        }
        fn configure(&mut self) -> Result<(), RigFault> {
            self.lifecycle.borrow_mut().push("configure");
            Ok(())
        }
        fn activate(&mut self) -> Result<(), RigFault> {
            self.lifecycle.borrow_mut().push("activate");
            Ok(())
        }
        fn deactivate(&mut self) -> Result<(), RigFault> {
            self.lifecycle.borrow_mut().push("deactivate");
            Ok(())
        }
        fn read(&mut self, time_s: f64) -> Result<RigInputs, RigFault> {
            self.reads_s.push(time_s);
            if self.fail_read_at == Some(self.reads_s.len() - 1) {
                return Err(RigFault::Encoder { joint: 1 });
            }
            Ok(RigInputs::default())
        }
        fn write(&mut self, time_s: f64, outputs: &RigOutputs) -> Result<(), RigFault> {
            self.writes_s.push(time_s);
            self.written.push(*outputs);
            if self.fail_write_at == Some(self.reads_s.len() - 1) && !outputs.brake_on {
                return Err(RigFault::Amplifier { joint: 0 });
            }
            Ok(())
        }
        fn set_operator_hand(&mut self, hand: &HandAnchor) {
            self.hands.push(*hand);
        }
    }

    /// A link that records everything and can be told to fail or to offer a command or hand.
    #[derive(Default)]
    struct Recorder {
        command: Option<Command>,
        hand: Option<HandInput>,
        states: Vec<State>,
        blocks: Vec<(u64, u32)>,
        wakes: Vec<u64>,
        fail_publish_at: Option<u64>,
    }
    impl Link for Recorder {
        fn latest_hand(&mut self) -> Result<Option<HandInput>, String> {
            Ok(self.hand.take())
        }
        fn receive_commands(&mut self, _tick: u64, mut f: impl FnMut(Option<&Command>)) -> Result<(), String> {
            if let Some(c) = self.command.take() {
                f(Some(&c));
            }
            Ok(())
        }
        fn publish_state(&mut self, state: &State) -> Result<(), String> {
            self.states.push(*state);
            if self.fail_publish_at == Some(state.tick) {
                return Err("DPM: publishing state: gone".into());
            }
            Ok(())
        }
        fn publish_telemetry(&mut self, block: &TelemetryBlock) -> Result<(), String> {
            self.blocks.push((block.block_seq, block.count));
            Ok(())
        }
        fn wake_host(&mut self) -> Result<(), String> {
            self.wakes.push(self.states.last().map_or(0, |s| s.tick));
            Ok(())
        }
    }

    /// A clock whose ticks are given (a real-time clock that skipped deadlines).
    struct Skipping(std::vec::IntoIter<u64>, u64);
    impl Clock for Skipping {
        fn wait(&mut self) -> Beat {
            let tick = self.0.next().expect("enough ticks");
            let overruns = tick - self.1;
            self.1 += 1;
            Beat { tick, period_s: 1e-3, lateness_s: 2e-6, compute_s: 3e-6, overruns, stop: false }
        }
        fn done(&mut self) {}
    }

    fn driver() -> Driver<NoteRig> {
        Driver::new(TargetCore::new(config()), NoteRig::default()).unwrap()
    }

    #[test]
    fn the_rig_advances_one_tick_per_tick_run_when_deadlines_are_skipped() {
        let mut d = driver();
        let ts2 = d.core().config().ts2_s;
        let mut clock = Skipping(vec![0, 1, 5, 6].into_iter(), 0);
        let mut link = Recorder::default();
        let last = d.run(&mut clock, &mut link, &mut NoProbe, Some(4)).unwrap();
        assert_eq!(d.rig().reads_s, vec![0.0, ts2, 2.0 * ts2, 3.0 * ts2], "the rig's own time: one tick per tick run");
        assert_eq!(link.states.iter().map(|s| s.time_s).collect::<Vec<_>>(), vec![0.0, ts2, 5.0 * ts2, 6.0 * ts2], "target time follows the deadlines");
        assert_eq!(
            (last.tick, last.overruns, last.period_s, last.lateness_s, last.compute_s),
            (6, 3, 1e-3, 2e-6, 3e-6),
            "the clock's measurements land in the state"
        );
        assert_eq!(d.next_tick(), 7);
    }

    #[test]
    fn the_outputs_reach_the_rig_the_computation_delay_after_its_read() {
        for delay in [0.0, 0.3, 1.0] {
            let mut d = Driver::new(TargetCore::new(TargetConfig { compute_delay_ticks: delay, ..config() }), NoteRig::default()).unwrap();
            let ts2 = d.core().config().ts2_s;
            let mut clock = SimClock::new(0, ts2);
            d.run(&mut clock, &mut Recorder::default(), &mut NoProbe, Some(3)).unwrap();
            let shifted: Vec<f64> = d.rig().reads_s.iter().map(|t| t + delay * ts2).collect();
            assert_eq!(d.rig().writes_s, shifted, "delay {delay} ticks");
        }
    }

    #[test]
    fn a_host_period_that_is_not_a_whole_number_of_ticks_wakes_at_the_first_tick_after_each_multiple() {
        // Fig. 6.10: Ts2 = 2 ms, Ts1 = 5 ms; the multiples 0, 5, 10, 15, 20 ms fall at or
        // before ticks 0, 3 (6 ms), 5, 8 (16 ms), 10.
        let cfg = TargetConfig { ts2_s: 2e-3, ticks_per_host: 2, ts1_s: Some(5e-3), velocity_window_s: 2e-3, ..config() };
        cfg.validate().unwrap();
        let mut d = Driver::new(TargetCore::new(cfg), NoteRig::default()).unwrap();
        let mut link = Recorder::default();
        let mut clock = SimClock::new(0, 2e-3);
        d.run(&mut clock, &mut link, &mut NoProbe, Some(11)).unwrap();
        assert_eq!(link.wakes, vec![0, 3, 5, 8, 10]);
        let bad = TargetConfig { ts2_s: 2e-3, ticks_per_host: 3, ts1_s: Some(5e-3), velocity_window_s: 2e-3, ..config() };
        assert!(bad.validate().unwrap_err().contains("ts1_s"));
        let late = TargetConfig { compute_delay_ticks: 1.5, ..config() };
        assert!(late.validate().unwrap_err().contains("compute_delay_ticks"));
    }

    #[test]
    fn the_host_wakes_once_per_host_period_and_at_the_final_tick_with_a_flush() {
        let mut d = driver();
        let k = d.core().config().ticks_per_host as u64;
        let mut link = Recorder::default();
        let mut clock = SimClock::new(0, d.core().config().ts2_s);
        d.run(&mut clock, &mut link, &mut NoProbe, Some(3 * k)).unwrap();
        assert_eq!(link.wakes, vec![0, k, 2 * k]);
        assert!(link.blocks.is_empty(), "no block is full yet");
        d.finish();
        let last = d.run(&mut clock, &mut link, &mut NoProbe, None).unwrap();
        assert_ne!(last.flags & state_flags::FINAL, 0);
        assert_ne!(last.flags & state_flags::SAFE, 0);
        assert_eq!(*link.wakes.last().unwrap(), 3 * k, "the final tick wakes the host");
        assert_eq!(link.blocks, vec![(0, 3 * k as u32 + 1)], "the final flush sends the partial block");
    }

    #[test]
    fn a_dpm_failure_makes_the_next_tick_safe_and_final_and_is_returned() {
        let mut d = driver();
        let mut link = Recorder { command: Some(arm_command(1)), fail_publish_at: Some(4), ..Recorder::default() };
        let mut clock = SimClock::new(0, d.core().config().ts2_s);
        let err = d.run(&mut clock, &mut link, &mut NoProbe, Some(100)).unwrap_err();
        assert!(err.contains("publishing state"), "{err}");
        let ticks: Vec<u64> = link.states.iter().map(|s| s.tick).collect();
        assert_eq!(ticks, vec![0, 1, 2, 3, 4, 5], "one more tick after the failure, then the run ends");
        assert_eq!(link.states[4].flags & state_flags::SAFE, 0, "armed until the failure");
        let last = link.states[5];
        assert_ne!(last.flags & state_flags::SAFE, 0);
        assert_ne!(last.flags & state_flags::FINAL, 0);
    }

    #[test]
    fn a_stop_beat_ends_the_run_and_side_inputs_are_checked_before_the_rig() {
        let mut d = driver();
        let mut link = Recorder { hand: Some(HandInput::new(1, [0.1, 0.1, 0.0], true)), ..Recorder::default() };
        let mut clock = SimClock::new(0, d.core().config().ts2_s);
        d.run(&mut clock, &mut link, &mut NoProbe, Some(1)).unwrap();
        link.hand = Some(HandInput::new(2, [f64::NAN, 0.0, 0.0], true));
        let s = d.step(&Beat { stop: true, ..clock.wait() }, &mut link, &mut NoProbe);
        assert_ne!(s.flags & state_flags::FINAL, 0);
        assert_eq!(d.rig().hands.len(), 1, "the invalid hand never reached the rig");
        assert_eq!(d.hand_counts(), (1, 1));
    }

    /// Arms the target, then runs ticks until `ticks` have run; the states.
    fn armed_run(rig: NoteRig, ticks: u64) -> (Driver<NoteRig>, Vec<State>) {
        let mut d = Driver::new(TargetCore::new(config()), rig).unwrap();
        let mut link = Recorder { command: Some(arm_command(1)), ..Recorder::default() };
        let mut clock = SimClock::new(0, d.core().config().ts2_s);
        d.run(&mut clock, &mut link, &mut NoProbe, Some(ticks)).unwrap();
        (d, link.states)
    }

    #[test]
    fn the_lifecycle_brackets_the_run_and_a_drop_deactivates_too() {
        let rig = NoteRig::default();
        let lifecycle = rig.lifecycle.clone();
        let mut d = Driver::new(TargetCore::new(config()), rig).unwrap();
        assert_eq!(*lifecycle.borrow(), ["configure", "activate"]);
        d.finish();
        let mut clock = SimClock::new(0, d.core().config().ts2_s);
        d.run(&mut clock, &mut Recorder::default(), &mut NoProbe, None).unwrap();
        assert_eq!(*lifecycle.borrow(), ["configure", "activate", "deactivate"], "after the final tick");
        drop(d);
        assert_eq!(lifecycle.borrow().len(), 3, "once only");
        let rig = NoteRig::default();
        let lifecycle = rig.lifecycle.clone();
        drop(Driver::new(TargetCore::new(config()), rig).unwrap());
        assert_eq!(*lifecycle.borrow(), ["configure", "activate", "deactivate"], "a driver dropped mid-run");
    }

    #[test]
    fn a_failed_read_is_the_safe_state_in_the_same_tick_with_its_cause() {
        let (d, states) = armed_run(NoteRig { fail_read_at: Some(3), ..NoteRig::default() }, 6);
        assert_eq!(states[2].flags & state_flags::SAFE, 0, "armed before the fault");
        let s = states[3];
        assert_ne!(s.flags & state_flags::SAFE, 0);
        assert_eq!(s.safe_cause, SafeCause::Encoder as u32);
        assert_eq!(d.rig().written[3], RigOutputs::SAFE, "the faulted tick writes the safe outputs");
        assert!(states[4..].iter().all(|s| s.flags & state_flags::SAFE != 0), "latched");
        assert_eq!(d.rig_faults().first, Some((3, RigFault::Encoder { joint: 1 })));
    }

    #[test]
    fn a_failed_write_is_the_safe_state_in_the_same_tick_and_the_rig_is_told_at_once() {
        let (d, states) = armed_run(NoteRig { fail_write_at: Some(3), ..NoteRig::default() }, 6);
        let s = states[3];
        assert_ne!(s.flags & state_flags::SAFE, 0, "the faulted tick's own state");
        assert_eq!(s.flags & state_flags::SERVO_ON, 0);
        assert_eq!(s.safe_cause, SafeCause::Amplifier as u32);
        // Tick 3 wrote twice: the drive that failed, then the safe outputs.
        assert_eq!(d.rig().written[4], RigOutputs::SAFE);
        assert!(d.rig().written[5..].iter().all(|o| *o == RigOutputs::SAFE));
    }

    #[test]
    fn a_fault_before_the_host_arms_is_the_cause_it_sees_and_blocks_the_re_arm() {
        let mut d = Driver::new(TargetCore::new(config()), NoteRig { fail_read_at: Some(0), ..NoteRig::default() }).unwrap();
        let mut clock = SimClock::new(0, d.core().config().ts2_s);
        let mut link = Recorder::default();
        d.step(&clock.wait(), &mut link, &mut NoProbe);
        clock.done();
        assert_eq!(link.states[0].safe_cause, SafeCause::Encoder as u32, "not \"startup\"");
        // The read at tick 1 succeeds: the host may re-arm from then on.
        link.command = Some(arm_command(1));
        let s = d.step(&clock.wait(), &mut link, &mut NoProbe);
        assert_eq!(s.flags & state_flags::SAFE, 0, "re-armed once the rig reads cleanly");
    }
}
