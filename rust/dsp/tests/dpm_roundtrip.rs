//! The DPM between a host and a target end: commands, state, telemetry and the wake-up flow,
//! a wrong prefix sees nothing, and the shared-memory files go when the ports do.

use core::time::Duration;
use knee_dsp::wire::layout::{TelemetryBlock, TELEMETRY_BLOCK};
use knee_dsp::wire::ports::{remove_run_files, run_files, HostPorts, TargetPorts};
use knee_dsp::{Command, State};

#[test]
fn commands_and_states_cross_and_files_are_removed() {
    let prefix = format!("t{}", std::process::id());
    {
        let target = TargetPorts::open(&prefix).unwrap();
        let host = HostPorts::open(&prefix, "test-host").unwrap();
        let other = HostPorts::open(&format!("{prefix}x"), "other-host").unwrap();
        let files = run_files(&prefix).unwrap();
        assert!(!files.is_empty(), "a run's files carry its prefix");
        for f in &files {
            use std::os::unix::fs::PermissionsExt;
            let mode = std::fs::metadata(f).unwrap().permissions().mode();
            assert_eq!(mode & 0o077, 0, "{} is readable by others: {mode:o}", f.display());
        }
        assert!(remove_run_files(&prefix).is_err(), "files of a live run must not be removed");

        let mut c = Command::safe();
        c.seq = 7;
        host.publish(&c).unwrap();
        let mut got = vec![];
        target.receive_commands(|c| got.push(c.seq)).unwrap();
        assert_eq!(got, vec![7]);

        let mut s = State::zeroed();
        s.tick = 99;
        target.publish_state(&s).unwrap();
        target.wake_host().unwrap();
        assert!(host.wait_wakeup(Duration::from_secs(1)).unwrap());
        assert_eq!(host.latest_state().unwrap().unwrap().tick, 99);
        assert!(other.latest_state().unwrap().is_none(), "another prefix must not see this run");
        assert!(!other.wait_wakeup(Duration::from_millis(10)).unwrap());

        let mut b = TelemetryBlock { layout_version: 1, count: TELEMETRY_BLOCK as u32, block_seq: 0, states: [s; TELEMETRY_BLOCK] };
        for seq in 0..3 {
            b.block_seq = seq;
            target.publish_telemetry(&b).unwrap();
        }
        let mut seqs = vec![];
        host.drain_telemetry(|b| seqs.push(b.block_seq)).unwrap();
        assert_eq!(seqs, vec![0, 1, 2]);
    }
    remove_run_files(&prefix).unwrap();
    let left = run_files(&prefix).unwrap();
    assert!(left.is_empty(), "shared memory left behind: {left:?}");
    remove_run_files(&format!("{prefix}x")).unwrap();
}
