//! The tick sequence shared by the real-time loop and the lockstep simulation:
//! read the rig → offer the commands received → run the core → write the rig.

use crate::tick::core::TargetCore;
use crate::wire::layout::{State, TelemetryBlock, LAYOUT_VERSION, TELEMETRY_BLOCK};
use knee_hal::Rig;

/// One tick at target time `time_s`, with the rig at `rig_time_s`; `offer` hands the core
/// whatever commands arrived since the last.
///
/// The two times differ only in the real-time loop with the simulated rig: when the process
/// stalls, the target's clock (deadlines) moves on, but the simulated world, which lives in the
/// same process, cannot have moved; it advances one tick per tick run.
#[inline]
pub fn run_tick<R: Rig>(core: &mut TargetCore, rig: &mut R, tick: u64, time_s: f64, rig_time_s: f64, offer: impl FnOnce(&mut TargetCore)) -> State {
    let inputs = rig.read(rig_time_s);
    offer(core);
    let (outputs, state) = core.tick(&inputs, tick, time_s);
    rig.write(rig_time_s, &outputs);
    state
}

/// Gathers states into [`TelemetryBlock`]s without allocating.
pub struct TelemetryBuilder {
    block: TelemetryBlock,
}

impl Default for TelemetryBuilder {
    fn default() -> Self {
        TelemetryBuilder {
            block: TelemetryBlock { layout_version: LAYOUT_VERSION, count: 0, block_seq: 0, states: [State::zeroed(); TELEMETRY_BLOCK] },
        }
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
