//! The host's side of the DPM as the binding uses it: the telemetry reader's loss count, and
//! the latency benchmark's receiver.

// Over the DPM: iceoryx2 services.
#![cfg(feature = "dpm")]

use knee_dsp::drive::bench::dpm_receive;
use knee_dsp::wire::host::TelemetryReader;
use knee_dsp::wire::layout::{TelemetryBlock, TELEMETRY_BLOCK};
use knee_dsp::wire::ports::{Allowed, CommandWriter, HostPorts, HostWriters, TargetPorts, TargetWriters};
use knee_dsp::wire::run_files::remove_run_files;
use knee_dsp::{Command, State};

#[test]
fn the_reader_returns_every_state_in_order_and_counts_lost_blocks() {
    let prefix = format!("r{}", std::process::id());
    {
        let target = TargetPorts::open(&prefix, TargetWriters { command: Allowed::First, hand: Allowed::First, handpiece: Allowed::Nobody }).unwrap();
        let host = HostPorts::open(&prefix, "test-host", HostWriters { handpiece: Allowed::Nobody, constraint: Allowed::Nobody }).unwrap();
        let mut reader = TelemetryReader::default();
        let mut b = TelemetryBlock { layout_version: 1, count: 2, block_seq: 0, states: [State::zeroed(); TELEMETRY_BLOCK] };
        for (seq, ticks) in [(0, [0, 1]), (1, [2, 3]), (3, [6, 7])] {
            b.block_seq = seq;
            b.states[0].tick = ticks[0];
            b.states[1].tick = ticks[1];
            target.publish_telemetry(&b).unwrap();
        }
        let ticks: Vec<u64> = reader.drain(&host).unwrap().iter().map(|s| s.tick).collect();
        assert_eq!(ticks, vec![0, 1, 2, 3, 6, 7], "a block's unused entries are not states");
        assert_eq!(reader.blocks_lost, 1, "block 2 never arrived");
        b.block_seq = 4;
        target.publish_telemetry(&b).unwrap();
        assert_eq!(reader.drain(&host).unwrap().len(), 2);
        assert_eq!(reader.blocks_lost, 1, "no gap since");
    }
    remove_run_files(&prefix).unwrap();
}

#[test]
fn the_latency_receiver_takes_its_stamp_from_state_tick() {
    let prefix = format!("l{}", std::process::id());
    {
        let p = prefix.clone();
        let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let stop = done.clone();
        // The receiver's subscriber may open after the first commands: send until it has its three.
        let sender = std::thread::spawn(move || {
            let writer = CommandWriter::open(&p, "test-sender").unwrap();
            let mut c = Command::safe();
            while !stop.load(std::sync::atomic::Ordering::SeqCst) {
                c.seq += 1;
                c.state_tick = knee_dsp::drive::timing::now_ns() as u64;
                writer.publish(&c).unwrap();
                std::thread::sleep(std::time::Duration::from_millis(1));
            }
        });
        let lat = dpm_receive(&prefix, 3, 10.0).unwrap();
        done.store(true, std::sync::atomic::Ordering::SeqCst);
        sender.join().unwrap();
        assert_eq!(lat.len(), 3);
        assert!(lat.iter().all(|ns| *ns >= 0.0), "now − the sender's stamp: {lat:?}");
    }
    remove_run_files(&prefix).unwrap();
}
