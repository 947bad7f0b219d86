//! The DPM's services over iceoryx2 (docs/architecture.md §4): their names and settings, the
//! node each process opens, and the gate every subscriber that steers the robot reads through.
//! Publish–subscribe with a buffer of one and safe overflow is "latest value" memory: each
//! sample is a whole snapshot, so no read is ever torn, and a slow reader never blocks the
//! target.

use crate::wire::layout::{CanFrame, Command, DrawnConstraint, HandInput, HandpieceSample, HostCycle, State, TelemetryBlock, WorkpieceBlocks};
use crate::wire::run_files::{iox_config, run_files};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

/// Commands the target can receive between two ticks.
pub const COMMAND_BUFFER: usize = 8;

/// Telemetry blocks a subscriber can hold before the oldest is dropped (a gap, counted).
pub const TELEMETRY_BUFFER: usize = 512;

/// Host cycles a reader can hold (a recorder keeps every one; the live view the newest).
pub const CYCLE_BUFFER: usize = 64;

/// CAN frames a reader can hold before the oldest is dropped (a gap in their `seq`).
pub const CAN_BUFFER: usize = 512;

/// Workpiece samples a reader can hold (33 KiB each) before the oldest is dropped.
pub const WORKPIECE_BUFFER: usize = 16;

/// The workpiece's changes go out this often while material goes, target time, s (5 Hz).
pub const WORKPIECE_EVERY_S: f64 = 0.2;

pub(crate) fn err(what: &str, e: impl core::fmt::Debug) -> String {
    format!("DPM: {what}: {e:?}")
}

pub(crate) type Sub<T> = Subscriber<ipc::Service, T, ()>;
pub(crate) type Pub<T> = Publisher<ipc::Service, T, ()>;

#[inline]
pub(crate) fn send<T: core::fmt::Debug + ZeroCopySend + Copy>(publisher: &Pub<T>, value: &T, what: &str) -> Result<(), String> {
    publisher.send_copy(*value).map(|_| ()).map_err(|e| err(what, e))
}

/// Which publisher of a service a subscriber takes samples from. The services that steer the
/// robot admit one publisher each (iceoryx2's `max_publishers(1)`), so no second writer can
/// even connect while the run's own is alive; the gate also refuses a publisher that takes a
/// freed slot later (a stale or forged writer after the run's own has died), by its
/// iceoryx2-unique id, which the launcher hands down from the writer's process.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Allowed {
    /// The run's writer, by its [`UniquePublisherId`](iceoryx2::port::publisher::Publisher::id) value.
    Only(u128),
    /// Whichever publisher sends first, and only it from then on (the target's state, whose
    /// publisher starts after its readers; benchmarks and tools).
    First,
    /// No publisher: every sample is refused (a run without a live view takes no mouse hand).
    Nobody,
}

impl Allowed {
    /// Parses the launcher's form: a publisher id in hex, `first` or `none`.
    pub fn parse(text: &str) -> Result<Allowed, String> {
        match text {
            "first" => Ok(Allowed::First),
            "none" => Ok(Allowed::Nobody),
            hex => u128::from_str_radix(hex, 16)
                .map(Allowed::Only)
                .map_err(|_| format!("publisher {hex:?}: give the writer's publisher id in hex (its ready line), `first` or `none`")),
        }
    }
}

/// A subscriber's [`Allowed`] and the samples it refused (cells: the ports are shared by
/// reference with the loop that reads them).
#[derive(Debug)]
struct Gate {
    allowed: core::cell::Cell<Allowed>,
    foreign: core::cell::Cell<u64>,
}

impl Gate {
    fn new(allowed: Allowed) -> Gate {
        Gate { allowed: allowed.into(), foreign: 0.into() }
    }

    #[inline]
    fn admits(&self, publisher: u128) -> bool {
        let ok = match self.allowed.get() {
            Allowed::Only(id) => id == publisher,
            Allowed::First => {
                self.allowed.set(Allowed::Only(publisher));
                true
            }
            Allowed::Nobody => false,
        };
        if !ok {
            self.foreign.set(self.foreign.get() + 1);
        }
        ok
    }
}

/// A subscriber behind its gate.
pub(crate) struct Gated<T: core::fmt::Debug + ZeroCopySend + 'static> {
    pub(crate) sub: Sub<T>,
    gate: Gate,
}

impl<T: core::fmt::Debug + ZeroCopySend + Copy + 'static> Gated<T> {
    pub(crate) fn new(sub: Sub<T>, allowed: Allowed) -> Gated<T> {
        Gated { sub, gate: Gate::new(allowed) }
    }

    /// Hands every sample received since the last call to `f`, oldest first: `Some` when its
    /// publisher is admitted, `None` (counted) when not.
    #[inline]
    pub(crate) fn drain(&self, what: &str, mut f: impl FnMut(Option<&T>)) -> Result<(), String> {
        while let Some(sample) = self.sub.receive().map_err(|e| err(what, e))? {
            if self.gate.admits(sample.header().publisher_id().value()) {
                f(Some(&sample));
            } else {
                f(None);
            }
        }
        Ok(())
    }

    /// Hands every admitted sample received since the last call to `f`, oldest first (the
    /// refused ones are counted).
    #[inline]
    pub(crate) fn each(&self, what: &str, mut f: impl FnMut(&T)) -> Result<(), String> {
        self.drain(what, |s| {
            if let Some(s) = s {
                f(s)
            }
        })
    }

    /// The oldest admitted sample not yet taken, if any (refused ones on the way are counted).
    pub(crate) fn next(&self, what: &str) -> Result<Option<T>, String> {
        while let Some(sample) = self.sub.receive().map_err(|e| err(what, e))? {
            if self.gate.admits(sample.header().publisher_id().value()) {
                return Ok(Some(*sample));
            }
        }
        Ok(None)
    }

    /// The newest admitted sample since the last call, if any.
    #[inline]
    pub(crate) fn latest(&self, what: &str) -> Result<Option<T>, String> {
        let mut last = None;
        self.drain(what, |s| {
            if let Some(s) = s {
                last = Some(*s);
            }
        })?;
        Ok(last)
    }

    /// Samples refused so far.
    pub(crate) fn foreign(&self) -> u64 {
        self.gate.foreign.get()
    }
}

pub use crate::tick::limits::PREFIX_CHARS_MAX;

pub(crate) struct Services {
    pub(crate) command: PubSubFactory<Command>,
    pub(crate) state: PubSubFactory<State>,
    pub(crate) telemetry: PubSubFactory<TelemetryBlock>,
    pub(crate) wakeup: iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
    pub(crate) hand: PubSubFactory<HandInput>,
    pub(crate) handpiece: PubSubFactory<HandpieceSample>,
    pub(crate) cycle: PubSubFactory<HostCycle>,
    pub(crate) constraint: PubSubFactory<DrawnConstraint>,
    pub(crate) can: PubSubFactory<CanFrame>,
    pub(crate) workpiece: PubSubFactory<WorkpieceBlocks>,
}

/// Readers other than the host and the target a run may have (live view, recorder, Foxglove
/// viewer, and tools or observers beside them).
pub const MAX_READERS: usize = 6;

pub(crate) fn node(prefix: &str, role: &str) -> Result<Node<ipc::Service>, String> {
    let cfg = iox_config(prefix)?;
    let name = NodeName::new(role).map_err(|e| err("node name", e))?;
    let node = NodeBuilder::new()
        .name(&name)
        .config(&cfg)
        // The process owns its signals (Python's Ctrl-C in the host, ours in the target).
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| err("creating node", e))?;
    owner_only(prefix)?;
    Ok(node)
}

/// The run's files are its owner's alone: iceoryx2 creates its node-id segment for everyone.
fn owner_only(prefix: &str) -> Result<(), String> {
    use std::os::unix::fs::PermissionsExt;
    for f in run_files(prefix)? {
        if let Ok(meta) = std::fs::symlink_metadata(&f) {
            let mode = meta.permissions().mode();
            if mode & 0o077 != 0 {
                std::fs::set_permissions(&f, std::fs::Permissions::from_mode(mode & 0o700)).map_err(|e| format!("DPM: restricting {}: {e}", f.display()))?;
            }
        }
    }
    Ok(())
}

fn service_name(prefix: &str, what: &str) -> Result<ServiceName, String> {
    ServiceName::new(&format!("knee/{prefix}/{what}")).map_err(|e| err("service name", e))
}

pub(crate) type PubSubFactory<T> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;

/// A publish–subscribe service's settings: every sample of it is a whole snapshot, and a slow
/// subscriber loses the oldest of its `buffer` samples (safe overflow), never blocking a writer.
struct PubSub {
    name: &'static str,
    /// Samples a subscriber keeps (1: latest value).
    buffer: usize,
    /// Samples a late subscriber receives on connecting.
    history: usize,
    publishers: usize,
    subscribers: usize,
}

fn pub_sub<T: core::fmt::Debug + ZeroCopySend>(node: &Node<ipc::Service>, prefix: &str, s: PubSub) -> Result<PubSubFactory<T>, String> {
    node.service_builder(&service_name(prefix, s.name)?)
        .publish_subscribe::<T>()
        .subscriber_max_buffer_size(s.buffer)
        .history_size(s.history)
        .enable_safe_overflow(true)
        .max_publishers(s.publishers)
        .max_subscribers(s.subscribers)
        .open_or_create()
        .map_err(|e| err(&format!("{} service", s.name), e))
}

pub(crate) fn services(node: &Node<ipc::Service>, prefix: &str) -> Result<Services, String> {
    // Every side asks for the same settings, so any may create the services. Each service
    // has one publisher: while the run's own writer is alive no other process can connect one
    // (iceoryx2 refuses it), and the subscribers' gates refuse any that takes a freed slot.
    // A few deep, so no command is lost between two ticks (a gap in `seq` is counted): the
    // target validates each and applies the newest valid one.
    // Readers (a recorder) may subscribe too: they log what was sent, the target alone acts.
    let command = pub_sub(node, prefix, PubSub { name: "command", buffer: COMMAND_BUFFER, history: 0, publishers: 1, subscribers: 2 + MAX_READERS })?;
    let state = pub_sub(node, prefix, PubSub { name: "state", buffer: 1, history: 1, publishers: 1, subscribers: 2 + MAX_READERS })?;
    let telemetry = pub_sub(node, prefix, PubSub { name: "telemetry", buffer: TELEMETRY_BUFFER, history: 0, publishers: 1, subscribers: 1 + MAX_READERS })?;
    let wakeup = node
        .service_builder(&service_name(prefix, "wakeup")?)
        .event()
        .max_notifiers(1)
        .max_listeners(1 + MAX_READERS)
        .open_or_create()
        .map_err(|e| err("wakeup event", e))?;
    // Latest value: the target wants where the hand is now, not where it was.
    let hand = pub_sub(node, prefix, PubSub { name: "hand", buffer: 1, history: 1, publishers: 1, subscribers: 2 })?;
    // Latest value, one publisher: the handpiece process is the only voice of the devices.
    let handpiece = pub_sub(node, prefix, PubSub { name: "handpiece", buffer: 1, history: 1, publishers: 1, subscribers: 2 + MAX_READERS })?;
    // A few deep: a recorder logs every cycle, the live view takes the newest.
    let cycle = pub_sub(node, prefix, PubSub { name: "cycle", buffer: CYCLE_BUFFER, history: 1, publishers: 1, subscribers: MAX_READERS })?;
    // Every frame on the handpiece's bus, for the readers' log (the bus may allow one reader only).
    let can = pub_sub(node, prefix, PubSub { name: "can", buffer: CAN_BUFFER, history: 0, publishers: 1, subscribers: MAX_READERS })?;
    // A few deep: a drawing is an event, not a latest value the host may skip.
    // Three readers: the host, which may swap it in, and the recorder and the Foxglove viewer,
    // which draw the one in force.
    let constraint = pub_sub(node, prefix, PubSub { name: "constraint", buffer: 4, history: 0, publishers: 1, subscribers: 3 })?;
    // The simulated workpiece's changed blocks, for the readers' scene; a slow reader loses
    // the oldest (a gap in `seq`), never the target's tick.
    let workpiece = pub_sub(node, prefix, PubSub { name: "workpiece", buffer: WORKPIECE_BUFFER, history: 0, publishers: 1, subscribers: MAX_READERS })?;
    Ok(Services { command, state, telemetry, wakeup, hand, handpiece, cycle, constraint, can, workpiece })
}
