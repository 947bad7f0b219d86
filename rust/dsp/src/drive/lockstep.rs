//! Lockstep: the target's ticks and the rig stepped in one process on simulated time
//! (docs/architecture.md §3). The host calls [`Lockstep::step`] once per host period with its command; the
//! command reaches the target `delay_ticks` ticks into the period, as it does in the
//! real-time run when the host takes less than a tick to answer its wake-up.

use crate::tick::core::TargetCore;
use crate::drive::cycle::run_tick;
use crate::tick::hand_input::{HandInput, HandIntake, HandRejection};
use crate::tick::handpiece_input::{HandpieceRejection, HandpieceSample};
use crate::wire::layout::{Command, State};
use knee_hal::{OperatorHook, Rig};

pub struct Lockstep<R: Rig> {
    core: TargetCore,
    rig: R,
    tick: u64,
    state: State,
    delay_ticks: u32,
    telemetry: Vec<State>,
    hands: HandIntake,
}

impl<R: Rig> Lockstep<R> {
    /// Starts at tick 0 (already run, so [`Lockstep::state`] is the first state).
    pub fn new(core: TargetCore, rig: R, delay_ticks: u32) -> Result<Lockstep<R>, String> {
        let k = core.config().ticks_per_host;
        if delay_ticks < 1 || delay_ticks > k {
            return Err(format!("host_delay_ticks = {delay_ticks}: must be between 1 and ticks_per_host = {k}"));
        }
        let mut ls = Lockstep { core, rig, tick: 0, state: State::zeroed(), delay_ticks, telemetry: Vec::new(), hands: HandIntake::default() };
        ls.run_one(None);
        Ok(ls)
    }

    pub fn state(&self) -> &State {
        &self.state
    }

    pub fn rig(&self) -> &R {
        &self.rig
    }

    fn run_one(&mut self, cmd: Option<&Command>) {
        let time_s = self.tick as f64 * self.core.config().ts2_s;
        let tick = self.tick;
        self.state = run_tick(&mut self.core, &mut self.rig, tick, time_s, time_s, |core| {
            if let Some(c) = cmd {
                let _ = core.offer(c, tick, time_s);
            }
        });
        self.telemetry.push(self.state);
        self.tick += 1;
    }

    /// One host period: `ticks_per_host` ticks, with `cmd` offered at the `delay_ticks`-th.
    pub fn step(&mut self, cmd: Option<&Command>) {
        let k = self.core.config().ticks_per_host;
        for i in 1..=k {
            self.run_one(if i == self.delay_ticks { cmd } else { None });
        }
    }

    /// The handpiece's state from the next tick on, through the same checks as the real-time
    /// loop's `handpiece` service (it arrives at the next tick's time).
    pub fn set_handpiece(&mut self, h: &HandpieceSample) -> Result<(), HandpieceRejection> {
        let time_s = self.tick as f64 * self.core.config().ts2_s;
        self.core.offer_handpiece(h, time_s)
    }

    /// Handpiece samples taken and refused.
    pub fn handpiece_counts(&self) -> (u64, u64) {
        self.core.handpiece().map_or((0, 0), |h| (h.accepted, h.rejected))
    }

    /// Ends the run: one last tick in the safe state with the FINAL flag.
    pub fn finish(&mut self) {
        self.core.finish();
        self.run_one(None);
    }

    /// The states of every tick since the last drain.
    pub fn drain(&mut self) -> Vec<State> {
        // The next chunk is likely as long as this one: start it with that room.
        let room = self.telemetry.len();
        core::mem::replace(&mut self.telemetry, Vec::with_capacity(room))
    }
}

impl<R: Rig + OperatorHook> Lockstep<R> {
    /// The simulated operator's hand (eq. 5.49's X_E2) from the next tick on, through the same
    /// checks as the real-time loop's `hand` service; an invalid sample changes nothing.
    pub fn set_hand(&mut self, h: &HandInput) -> Result<(), HandRejection> {
        self.hands.offer(h, &mut self.rig)
    }

    /// Hand samples applied and refused.
    pub fn hand_counts(&self) -> (u64, u64) {
        (self.hands.accepted, self.hands.rejected)
    }
}
