//! The host's side of the DPM beyond the ports themselves: the telemetry reader that counts
//! lost blocks, the state rows handed to Python, and a wake-up wait in slices (so the host
//! can handle its signals while it waits).

use crate::wire::layout::{State, TelemetryBlock, STATE_COLUMNS};
use crate::wire::ports::{HostPorts, ReaderPorts};
use core::time::Duration;

/// Every state as a row of [`STATE_COLUMNS`], the rows one after another.
pub fn state_rows(states: &[State]) -> Vec<f64> {
    let w = STATE_COLUMNS.len();
    let mut data = vec![0.0; states.len() * w];
    for (s, row) in states.iter().zip(data.chunks_exact_mut(w)) {
        s.write_row(row);
    }
    data
}

/// One state as a row of [`STATE_COLUMNS`].
pub fn state_row(state: &State) -> Vec<f64> {
    state_rows(core::slice::from_ref(state))
}

/// A subscriber of the `telemetry` service (the host, or a reader).
pub trait TelemetrySource {
    fn drain_telemetry(&self, f: impl FnMut(&TelemetryBlock)) -> Result<(), String>;
}

impl TelemetrySource for HostPorts {
    fn drain_telemetry(&self, f: impl FnMut(&TelemetryBlock)) -> Result<(), String> {
        HostPorts::drain_telemetry(self, f)
    }
}

impl TelemetrySource for ReaderPorts {
    fn drain_telemetry(&self, f: impl FnMut(&TelemetryBlock)) -> Result<(), String> {
        ReaderPorts::drain_telemetry(self, f)
    }
}

/// A reading of the telemetry: every tick's state, in order, and the blocks lost
/// (dropped by the DPM because the host read too late), found by the gaps in `block_seq`.
#[derive(Default)]
pub struct TelemetryReader {
    next_block: Option<u64>,
    pub blocks_lost: u64,
}

impl TelemetryReader {
    /// The states of every block received since the last call.
    pub fn drain(&mut self, ports: &impl TelemetrySource) -> Result<Vec<State>, String> {
        let mut states = Vec::new();
        ports.drain_telemetry(|b| {
            if let Some(n) = self.next_block {
                self.blocks_lost += b.block_seq.saturating_sub(n);
            }
            self.next_block = Some(b.block_seq + 1);
            states.extend_from_slice(&b.states[..b.count as usize]);
        })?;
        Ok(states)
    }
}

/// Waits up to `timeout_s` in slices of at most `slice`: `wait` waits one slice (true: the
/// event came), `between` runs after each empty slice and may end the wait with its error.
pub fn wait_in_slices<E>(
    timeout_s: f64,
    slice: Duration,
    mut wait: impl FnMut(Duration) -> Result<bool, E>,
    mut between: impl FnMut() -> Result<(), E>,
) -> Result<bool, E> {
    let mut left = timeout_s.max(0.0);
    loop {
        let this = left.min(slice.as_secs_f64());
        if wait(Duration::from_secs_f64(this))? {
            return Ok(true);
        }
        left -= this;
        between()?;
        if left <= 0.0 {
            return Ok(false);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::layout::{command_flags, state_flags};

    #[test]
    fn rows_follow_the_state_columns() {
        let mut a = State::zeroed();
        a.tick = 3;
        let mut b = State::zeroed();
        b.tick = 4;
        let rows = state_rows(&[a, b]);
        let w = STATE_COLUMNS.len();
        let tick = STATE_COLUMNS.iter().position(|c| *c == "tick").unwrap();
        assert_eq!(rows.len(), 2 * w);
        assert_eq!((rows[tick], rows[w + tick]), (3.0, 4.0));
        assert_eq!(state_row(&b), rows[w..].to_vec());
    }

    #[test]
    fn the_wait_ends_on_the_event_on_the_timeout_or_on_an_error_between_slices() {
        let mut calls = vec![];
        let got: Result<bool, ()> = wait_in_slices(
            0.12,
            Duration::from_millis(50),
            |d| {
                calls.push(d.as_secs_f64());
                Ok(false)
            },
            || Ok(()),
        );
        assert_eq!(got, Ok(false));
        assert_eq!(calls.len(), 3, "{calls:?}");
        assert!((calls[2] - 0.02).abs() < 1e-9, "the last slice is what is left: {calls:?}");
        let mut n = 0;
        assert_eq!(
            wait_in_slices::<()>(
                1.0,
                Duration::from_millis(50),
                |_| {
                    n += 1;
                    Ok(n == 2)
                },
                || Ok(())
            ),
            Ok(true)
        );
        assert_eq!(wait_in_slices(1.0, Duration::from_millis(50), |_| Ok(false), || Err("interrupted")), Err("interrupted"));
    }

    #[test]
    fn the_flag_names_cover_every_bit_once() {
        let or = command_flags::NAMED.iter().fold(0, |acc, (_, b)| {
            assert_eq!(acc & b, 0, "a bit named twice");
            acc | b
        });
        assert_eq!(or, command_flags::ALL);
        let or = state_flags::NAMED.iter().fold(0, |acc, (_, b)| acc | b);
        assert_eq!(or.count_ones() as usize, state_flags::NAMED.len());
    }
}
