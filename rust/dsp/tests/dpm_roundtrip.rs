//! The DPM between a host and a target end: commands, state, telemetry and the wake-up flow,
//! a wrong prefix sees nothing, and the shared-memory files go when the ports do.

// Over the DPM: iceoryx2 services.
#![cfg(feature = "dpm")]

use core::time::Duration;
use knee_dsp::wire::layout::{DrawnConstraint, TelemetryBlock, TELEMETRY_BLOCK};
use knee_dsp::wire::ports::{Allowed, CommandWriter, HostPorts, HostWriters, ReaderPorts, TargetPorts, TargetWriters};
use knee_dsp::wire::run_files::{remove_run_files, run_files};
use knee_dsp::{Command, State};

#[test]
fn commands_and_states_cross_and_files_are_removed() {
    let prefix = format!("t{}", std::process::id());
    {
        let host = HostPorts::open(&prefix, "test-host", HostWriters { handpiece: Allowed::Nobody, constraint: Allowed::Nobody }).unwrap();
        let writers = TargetWriters { command: Allowed::Only(host.command_publisher_id()), hand: Allowed::Nobody, handpiece: Allowed::Nobody };
        let target = TargetPorts::open(&prefix, writers).unwrap();
        let other = HostPorts::open(&format!("{prefix}x"), "other-host", HostWriters { handpiece: Allowed::Nobody, constraint: Allowed::Nobody }).unwrap();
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
        target.receive_commands(|c| got.push(c.map(|c| c.seq))).unwrap();
        assert_eq!(got, vec![Some(7)]);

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

/// Only the run's host commands the target: while it lives no other process can even open a
/// command publisher, and one that takes the slot once the host is gone is refused by id and
/// counted, whatever its seq (a forger's seq far ahead must not lock a host out either).
#[test]
fn only_the_runs_host_commands_the_target() {
    let prefix = format!("g{}", std::process::id());
    {
        let host = HostPorts::open(&prefix, "test-host", HostWriters { handpiece: Allowed::Nobody, constraint: Allowed::Nobody }).unwrap();
        let writers = TargetWriters { command: Allowed::Only(host.command_publisher_id()), hand: Allowed::Nobody, handpiece: Allowed::Nobody };
        let target = TargetPorts::open(&prefix, writers).unwrap();
        let e = CommandWriter::open(&prefix, "forger").err().expect("a second command publisher must be refused");
        assert!(e.contains("one publisher"), "{e}");
        let mut c = Command::safe();
        c.seq = 1;
        host.publish(&c).unwrap();
        drop(host);
        let forger = CommandWriter::open(&prefix, "forger").unwrap();
        c.seq = 10_000_001;
        forger.publish(&c).unwrap();
        let mut got = vec![];
        target.receive_commands(|c| got.push(c.map(|c| c.seq))).unwrap();
        assert_eq!(got, vec![Some(1), None], "the forger's command is handed on as refused");
        assert_eq!(target.intake_counts().foreign_commands, 1);
    }
    remove_run_files(&prefix).unwrap();
}

/// Every service that carries a writer's word admits one publisher: a second one is refused at
/// connect on each, whichever port type asks.
#[test]
fn every_service_admits_one_writer() {
    use knee_dsp::wire::ports::{HandWriter, HandpiecePorts, ReaderPorts};
    let prefix = format!("w{}", std::process::id());
    {
        let none = HostWriters { handpiece: Allowed::Nobody, constraint: Allowed::Nobody };
        let host = HostPorts::open(&prefix, "test-host", none).unwrap();
        let target = TargetPorts::open(
            &prefix,
            TargetWriters { command: Allowed::Only(host.command_publisher_id()), hand: Allowed::Nobody, handpiece: Allowed::Nobody },
        )
        .unwrap();
        let handpiece = HandpiecePorts::open(&prefix, "test-handpiece").unwrap();
        let hand = HandWriter::open(&prefix, "test-hand").unwrap();
        let drawer = ReaderPorts::open(&prefix, "test-live", true).unwrap();
        let refusals = [
            ("command (and cycle)", HostPorts::open(&prefix, "second-host", none).err()),
            ("command", CommandWriter::open(&prefix, "second-writer").err()),
            (
                "state, telemetry, wakeup",
                TargetPorts::open(&prefix, TargetWriters { command: Allowed::Nobody, hand: Allowed::Nobody, handpiece: Allowed::Nobody }).err(),
            ),
            ("handpiece", HandpiecePorts::open(&prefix, "second-handpiece").err()),
            ("hand", HandWriter::open(&prefix, "second-hand").err()),
            ("constraint", ReaderPorts::open(&prefix, "second-live", true).err()),
        ];
        for (what, refused) in refusals {
            assert!(refused.is_some(), "a second writer of {what} was admitted");
        }
        // A reader that does not write is welcome.
        assert!(ReaderPorts::open(&prefix, "a-reader", false).is_ok());
        drop((host, target, handpiece, hand, drawer));
    }
    remove_run_files(&prefix).unwrap();
}

/// A drawing reaches the host and the readers that watch the drawings (the recorder and the
/// Foxglove viewer, which draw the constraint in force); a third watcher is refused, a reader
/// that does not watch sees none.
#[test]
fn a_drawing_reaches_the_host_and_the_watching_readers() {
    let prefix = format!("d{}", std::process::id());
    {
        let drawer = ReaderPorts::open(&prefix, "test-live", true).unwrap();
        let id = drawer.constraint_publisher_id().unwrap();
        let host = HostPorts::open(&prefix, "test-host", HostWriters { handpiece: Allowed::Nobody, constraint: Allowed::Only(id) }).unwrap();
        let mut recorder = ReaderPorts::open(&prefix, "test-recorder", false).unwrap();
        recorder.watch_drawings().unwrap();
        let mut viewer = ReaderPorts::open(&prefix, "test-viewer", false).unwrap();
        viewer.watch_drawings().unwrap();
        let mut third = ReaderPorts::open(&prefix, "third-watcher", false).unwrap();
        assert!(third.watch_drawings().is_err(), "a third watcher of the drawings was admitted");
        let plain = ReaderPorts::open(&prefix, "a-reader", false).unwrap();
        let square = [[0.1, 0.1], [0.12, 0.1], [0.12, 0.12], [0.1, 0.12]];
        drawer.publish_constraint(&DrawnConstraint::new(5, &square).unwrap()).unwrap();
        let at_host = host.take_constraint().unwrap().unwrap();
        let at_recorder = recorder.take_drawing().unwrap().unwrap();
        let at_viewer = viewer.take_drawing().unwrap().unwrap();
        assert_eq!((at_host.seq, at_recorder.seq, at_viewer.seq), (5, 5, 5));
        assert_eq!(at_recorder.points().unwrap(), &square[..]);
        assert!(plain.take_drawing().unwrap().is_none());
        drop((drawer, host, recorder, viewer, third, plain));
    }
    remove_run_files(&prefix).unwrap();
}
