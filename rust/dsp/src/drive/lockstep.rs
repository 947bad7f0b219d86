//! Lockstep: the target's ticks and the rig stepped in one process on simulated time: the
//! [`Driver`] on a [`SimClock`], with an in-process slot as its link. The host calls [`Lockstep::step`] once per host period with its command; the command
//! reaches the target `delay_ticks` ticks into the period, as it does in the real-time run
//! when the host takes less than a tick to answer its wake-up.

use crate::drive::driver::{Clock, Driver, Link, NoProbe, SimClock};
use crate::tick::core::TargetCore;
use crate::tick::hand_input::HandRejection;
use crate::tick::handpiece_input::HandpieceRejection;
use crate::wire::layout::{Command, HandInput, HandpieceSample, State, TelemetryBlock};
use knee_hal::Rig;

/// The in-process link: the command due this tick, and every tick's state.
#[derive(Default)]
struct Slot {
    command: Option<Command>,
    states: Vec<State>,
}

impl Link for Slot {
    /// The lockstep's hand arrives through [`Lockstep::set_hand`], checked at once.
    #[inline]
    fn latest_hand(&mut self) -> Result<Option<HandInput>, String> {
        Ok(None)
    }

    #[inline]
    fn receive_commands(&mut self, _tick: u64, mut f: impl FnMut(Option<&Command>)) -> Result<(), String> {
        if let Some(c) = self.command.take() {
            f(Some(&c));
        }
        Ok(())
    }

    /// Every tick's state, not only the newest: the lockstep's telemetry loses nothing.
    #[inline]
    fn publish_state(&mut self, state: &State) -> Result<(), String> {
        self.states.push(*state);
        Ok(())
    }

    /// The blocks repeat the states already kept.
    #[inline]
    fn publish_telemetry(&mut self, _block: &TelemetryBlock) -> Result<(), String> {
        Ok(())
    }

    /// The host's call to [`Lockstep::step`] is its wake-up.
    #[inline]
    fn wake_host(&mut self) -> Result<(), String> {
        Ok(())
    }
}

pub struct Lockstep<R: Rig> {
    driver: Driver<R>,
    clock: SimClock,
    slot: Slot,
    state: State,
    delay_ticks: u32,
}

impl<R: Rig> Lockstep<R> {
    /// Starts at tick 0 (already run, so [`Lockstep::state`] is the first state).
    pub fn new(core: TargetCore, rig: R, delay_ticks: u32) -> Result<Lockstep<R>, String> {
        let (k, ts2_s) = (core.config().ticks_per_host, core.config().ts2_s);
        if delay_ticks < 1 || delay_ticks > k {
            return Err(format!("host_delay_ticks = {delay_ticks}: must be between 1 and ticks_per_host = {k}"));
        }
        let mut ls = Lockstep { driver: Driver::new(core, rig)?, clock: SimClock::new(0, ts2_s), slot: Slot::default(), state: State::zeroed(), delay_ticks };
        ls.run_one(None);
        Ok(ls)
    }

    pub fn state(&self) -> &State {
        &self.state
    }

    pub fn rig(&self) -> &R {
        self.driver.rig()
    }

    /// The rig between host periods (a simulated rig's probing hand is given its touch here).
    pub fn rig_mut(&mut self) -> &mut R {
        self.driver.rig_mut()
    }

    fn run_one(&mut self, cmd: Option<&Command>) {
        self.slot.command = cmd.copied();
        let beat = self.clock.wait();
        self.state = self.driver.step(&beat, &mut self.slot, &mut NoProbe);
        self.clock.done();
    }

    /// One host period: the ticks up to and including the next wake-up (`ticks_per_host` of
    /// them when Ts1 is a whole multiple of Ts2; else ⌊Ts1/Ts2⌋ or one more, as the target's
    /// clock crosses each multiple of Ts1), with `cmd` offered at the `delay_ticks`-th.
    pub fn step(&mut self, cmd: Option<&Command>) {
        let config = self.driver.core().config();
        let start = config.host_period_of(self.state.tick);
        let mut i = 0;
        loop {
            i += 1;
            self.run_one(if i == self.delay_ticks { cmd } else { None });
            if self.driver.core().config().host_period_of(self.state.tick) != start {
                break;
            }
        }
    }

    /// Ends the run: one last tick in the safe state with the FINAL flag.
    pub fn finish(&mut self) {
        self.driver.finish();
        self.run_one(None);
    }

    /// The states of every tick since the last drain.
    pub fn drain(&mut self) -> Vec<State> {
        // The next chunk is likely as long as this one: start it with that room.
        let room = self.slot.states.len();
        core::mem::replace(&mut self.slot.states, Vec::with_capacity(room))
    }

    /// The simulated operator's hand (eq. 5.49's X_E2) from the next tick on, through the same
    /// checks as the real-time loop's `hand` service; an invalid sample changes nothing.
    pub fn set_hand(&mut self, h: &HandInput) -> Result<(), HandRejection> {
        self.driver.offer_hand(h)
    }

    /// Hand samples applied and refused.
    pub fn hand_counts(&self) -> (u64, u64) {
        self.driver.hand_counts()
    }

    /// The handpiece's state from the next tick on, through the same checks as the real-time
    /// loop's `handpiece` service (it arrives at the next tick's time).
    pub fn set_handpiece(&mut self, h: &HandpieceSample) -> Result<(), HandpieceRejection> {
        let time_s = self.driver.next_tick() as f64 * self.driver.core().config().ts2_s;
        self.driver.offer_handpiece(h, time_s)
    }

    /// Handpiece samples taken and refused.
    pub fn handpiece_counts(&self) -> (u64, u64) {
        self.driver.handpiece_counts()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::tick::core::tests::{arm_command, config};
    use knee_hal::testing::StillRig;

    fn still() -> StillRig {
        StillRig(config().io)
    }

    #[test]
    fn a_host_period_runs_to_the_next_wake_up_when_ts1_is_not_a_whole_number_of_ticks() {
        use crate::tick::config::TargetConfig;
        let cfg = TargetConfig { ts2_s: 2e-3, ticks_per_host: 2, ts1_s: Some(5e-3), velocity_window_s: 2e-3, ..config() };
        let mut ls = Lockstep::new(TargetCore::new(cfg), still(), 1).unwrap();
        let ends: Vec<u64> = (0..4)
            .map(|_| {
                ls.step(None);
                ls.state().tick
            })
            .collect();
        assert_eq!(ends, vec![3, 5, 8, 10], "3, 2, 3, 2 ticks: 5 ms on average");
    }

    #[test]
    fn the_command_lands_delay_ticks_into_the_period_and_every_tick_is_kept() {
        let k = config().ticks_per_host as u64;
        for delay in [1, 3] {
            let mut ls = Lockstep::new(TargetCore::new(config()), still(), delay).unwrap();
            ls.step(Some(&arm_command(1)));
            let states = ls.drain();
            assert_eq!(states.iter().map(|s| s.tick).collect::<Vec<_>>(), (0..=k).collect::<Vec<_>>());
            assert_eq!(ls.state().cmd_accepted_tick, delay as u64, "host_delay_ticks = {delay}");
            assert_eq!(states[delay as usize - 1].cmd_seq, 0, "not before its tick");
            assert_eq!(states[delay as usize].cmd_seq, 1);
        }
        assert!(Lockstep::new(TargetCore::new(config()), still(), 0).is_err());
        assert!(Lockstep::new(TargetCore::new(config()), still(), k as u32 + 1).is_err());
    }
}
