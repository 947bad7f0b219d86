//! The dual-ported memory over iceoryx2 (docs/architecture.md §4).
//!
//! Ten services under a per-run prefix: `command` (host → target), `state` and `telemetry`
//! (target → host and readers), the `wakeup` event, `handpiece` (handpiece process → target,
//! host and readers: the CAN devices' state, which the target acts on itself), `cycle` (host →
//! readers: what each host cycle decided), `constraint` (live view → host: a drawn curve),
//! `hand` (live view or script → target: the simulated operator's hand of eq. 5.49, not part
//! of the robot's command; a real rig ignores it), and `can` (handpiece process → readers: every
//! frame on its bus, for the log), and `workpiece` (target → readers: the simulated workpiece's
//! changed blocks, between ticks). The prefix is also iceoryx2's file prefix, so the
//! shared-memory files of one run carry its name and two runs can never meet. Publish–
//! subscribe with a buffer of one and safe overflow is "latest value" memory: each sample is a
//! whole snapshot, so no read is ever torn, and a slow reader never blocks the target.
//!
//! The role bundles: the ports each process of a run opens (target, host, handpiece, readers),
//! over the services of `wire::services`.

use crate::drive::driver::Link;
use crate::wire::layout::{
    CanFrame, Command, DrawnConstraint, HandInput, HandpieceSample, HostCycle, State, TelemetryBlock, WorkpieceBlocks, WORKPIECE_MAX_BLOCKS,
};
pub use crate::wire::services::Allowed;
use crate::wire::services::{
    err, node, send, services, Gated, Pub, PubSubFactory, Services, CAN_BUFFER, COMMAND_BUFFER, CYCLE_BUFFER, TELEMETRY_BUFFER, WORKPIECE_BUFFER,
    WORKPIECE_EVERY_S,
};
use core::cell::RefCell;
use core::time::Duration;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use knee_hal::Rig;

/// The writers a target takes samples from, as the launcher hands them down.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TargetWriters {
    pub command: Allowed,
    pub hand: Allowed,
    pub handpiece: Allowed,
}

/// Samples a target's gates refused.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct IntakeCounts {
    /// Commands from a publisher other than the run's host.
    pub foreign_commands: u64,
    pub foreign_hands: u64,
    pub foreign_handpiece: u64,
}

/// The target's ends of the DPM.
pub struct TargetPorts {
    command: Gated<Command>,
    state: Publisher<ipc::Service, State, ()>,
    telemetry: Publisher<ipc::Service, TelemetryBlock, ()>,
    wakeup: Notifier<ipc::Service>,
    hand: Gated<HandInput>,
    handpiece: Gated<HandpieceSample>,
    workpiece: Publisher<ipc::Service, WorkpieceBlocks, ()>,
    feed: RefCell<WorkpieceFeed>,
    _services: Services,
    _node: Node<ipc::Service>,
}

/// The workpiece's feed: its sample, made once, and where it stands.
struct WorkpieceFeed {
    sample: Box<WorkpieceBlocks>,
    next_s: f64,
    /// Blocks taken before the last sample's time still wait (a full sample went out).
    more: bool,
    counts: WorkpieceCounts,
}

/// What the workpiece's feed sent over a run.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct WorkpieceCounts {
    pub samples: u64,
    pub blocks: u64,
    /// Samples that could not be sent (the first error's text); the run goes on.
    pub errors: u64,
    pub first_error: Option<String>,
}

impl TargetPorts {
    pub fn open(prefix: &str, writers: TargetWriters) -> Result<TargetPorts, String> {
        let node = node(prefix, "knee-target")?;
        let s = services(&node, prefix)?;
        Ok(TargetPorts {
            command: Gated::new(
                s.command.subscriber_builder().buffer_size(COMMAND_BUFFER).create().map_err(|e| err("command subscriber", e))?,
                writers.command,
            ),
            state: s.state.publisher_builder().create().map_err(|e| err("state publisher", e))?,
            telemetry: s.telemetry.publisher_builder().create().map_err(|e| err("telemetry publisher", e))?,
            wakeup: s.wakeup.notifier_builder().create().map_err(|e| err("wakeup notifier", e))?,
            hand: Gated::new(s.hand.subscriber_builder().buffer_size(1).create().map_err(|e| err("hand subscriber", e))?, writers.hand),
            handpiece: Gated::new(s.handpiece.subscriber_builder().buffer_size(1).create().map_err(|e| err("handpiece subscriber", e))?, writers.handpiece),
            workpiece: writer(&s.workpiece, "workpiece publisher")?,
            feed: RefCell::new(WorkpieceFeed { sample: Box::new(WorkpieceBlocks::zeroed()), next_s: 0.0, more: false, counts: WorkpieceCounts::default() }),
            _services: s,
            _node: node,
        })
    }

    /// The newest handpiece sample from the run's handpiece process, if one arrived since the
    /// last call (unvalidated).
    #[inline]
    pub fn latest_handpiece(&self) -> Result<Option<HandpieceSample>, String> {
        self.handpiece.latest("receiving handpiece")
    }

    /// Hands every command received since the last call to `f`, oldest first: `Some` from the
    /// run's host, `None` from any other publisher (refused, for the core to count).
    #[inline]
    pub fn receive_commands(&self, f: impl FnMut(Option<&Command>)) -> Result<(), String> {
        self.command.drain("receiving command", f)
    }

    /// The newest hand sample from the run's live view, if one arrived since the last call (unvalidated).
    #[inline]
    pub fn latest_hand(&self) -> Result<Option<HandInput>, String> {
        self.hand.latest("receiving hand")
    }

    pub fn intake_counts(&self) -> IntakeCounts {
        IntakeCounts { foreign_commands: self.command.foreign(), foreign_hands: self.hand.foreign(), foreign_handpiece: self.handpiece.foreign() }
    }

    #[inline]
    pub fn publish_state(&self, s: &State) -> Result<(), String> {
        send(&self.state, s, "publishing state")
    }

    #[inline]
    pub fn publish_telemetry(&self, b: &TelemetryBlock) -> Result<(), String> {
        let sample = self.telemetry.loan_uninit().map_err(|e| err("loaning telemetry", e))?;
        sample.write_payload(*b).send().map(|_| ()).map_err(|e| err("publishing telemetry", e))
    }

    #[inline]
    pub fn wake_host(&self) -> Result<(), String> {
        self.wakeup.notify().map(|_| ()).map_err(|e| err("notifying host", e))
    }

    /// Between two ticks: every [`WORKPIECE_EVERY_S`] of target time, and at once while
    /// blocks wait, at most one sample of the rig's changed blocks (none without a workpiece
    /// or without changes). Bounded: [`WORKPIECE_MAX_BLOCKS`] blocks copied; allocates nothing.
    /// With `flush`, due whatever the time (after the loop). Returns whether blocks still wait.
    pub fn feed_workpiece<R: Rig>(&self, rig: &mut R, state: &State, flush: bool) -> bool {
        let mut feed = self.feed.borrow_mut();
        if !(flush || feed.more || state.time_s >= feed.next_s) {
            return false;
        }
        if !feed.more {
            feed.next_s = state.time_s + WORKPIECE_EVERY_S;
        }
        let f = &mut *feed;
        let s = &mut *f.sample;
        let n = rig.take_workpiece_blocks(&mut s.blocks, &mut s.voxels).unwrap_or_default();
        f.more = n == WORKPIECE_MAX_BLOCKS;
        if n == 0 {
            return false;
        }
        if let Some(w) = rig.workpiece_view() {
            s.origin_m = w.origin_m;
            s.voxel_m = w.voxel_m;
            s.dims = [w.dims[0] as u32, w.dims[1] as u32, w.dims[2] as u32];
            s.removed_m3 = w.removed_m3;
        }
        s.count = n as u32;
        s.seq += 1;
        s.time_s = state.time_s;
        s.more = f.more as u32;
        let sent = self
            .workpiece
            .loan_uninit()
            .map_err(|e| err("loaning workpiece", e))
            .and_then(|l| l.write_payload(*s).send().map_err(|e| err("publishing workpiece", e)));
        match sent {
            Ok(_) => {
                f.counts.samples += 1;
                f.counts.blocks += n as u64;
            }
            Err(e) => {
                f.counts.errors += 1;
                f.counts.first_error.get_or_insert(e);
            }
        }
        f.more
    }

    pub fn workpiece_counts(&self) -> WorkpieceCounts {
        self.feed.borrow().counts.clone()
    }
}

/// The one publisher of a service. iceoryx2 refuses a second while the first lives: the
/// message says why, for the process that tried.
fn writer<T: core::fmt::Debug + ZeroCopySend>(factory: &PubSubFactory<T>, what: &str) -> Result<Pub<T>, String> {
    factory.publisher_builder().create().map_err(|e| match e {
        iceoryx2::port::publisher::PublisherCreateError::ExceedsMaxSupportedPublishers => {
            format!("DPM: {what}: the service already has its one publisher, the run's own; no other process may write it")
        }
        e => err(what, e),
    })
}

/// A command publisher alone: for tools, benchmarks and fault tests that only write.
pub struct CommandWriter {
    command: Pub<Command>,
    _services: Services,
    _node: Node<ipc::Service>,
}

impl CommandWriter {
    pub fn open(prefix: &str, role: &str) -> Result<CommandWriter, String> {
        let node = node(prefix, role)?;
        let s = services(&node, prefix)?;
        Ok(CommandWriter { command: writer(&s.command, "command publisher")?, _services: s, _node: node })
    }

    /// This writer's iceoryx2 publisher id, for the target's gate ([`Allowed::Only`]).
    pub fn publisher_id(&self) -> u128 {
        self.command.id().value()
    }

    pub fn publish(&self, c: &Command) -> Result<(), String> {
        send(&self.command, c, "publishing command")
    }
}

/// The simulated operator's end of the `hand` service (the live view's mouse, or a script).
pub struct HandWriter {
    hand: Pub<HandInput>,
    _services: Services,
    _node: Node<ipc::Service>,
}

impl HandWriter {
    pub fn open(prefix: &str, role: &str) -> Result<HandWriter, String> {
        let node = node(prefix, role)?;
        let s = services(&node, prefix)?;
        Ok(HandWriter { hand: writer(&s.hand, "hand publisher")?, _services: s, _node: node })
    }

    /// This writer's iceoryx2 publisher id, for the target's gate.
    pub fn publisher_id(&self) -> u128 {
        self.hand.id().value()
    }

    pub fn publish(&self, h: &HandInput) -> Result<(), String> {
        send(&self.hand, h, "publishing hand")
    }
}

fn wait_on(listener: &Listener<ipc::Service>, timeout: Duration) -> Result<bool, String> {
    match listener.timed_wait(|_| {}, timeout) {
        Ok(n) => Ok(n > 0),
        Err(ListenerWaitError::InterruptSignal) => Ok(false),
        Err(e) => Err(err("waiting for wake-up", e)),
    }
}

/// The writers a host takes samples from besides the target (whose state it pins on first).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HostWriters {
    pub handpiece: Allowed,
    pub constraint: Allowed,
}

/// The host's ends of the DPM.
pub struct HostPorts {
    command: Pub<Command>,
    state: Gated<State>,
    telemetry: Gated<TelemetryBlock>,
    wakeup: Listener<ipc::Service>,
    handpiece: Gated<HandpieceSample>,
    cycle: Pub<HostCycle>,
    constraint: Gated<DrawnConstraint>,
    _services: Services,
    _node: Node<ipc::Service>,
}

impl HostPorts {
    pub fn open(prefix: &str, role: &str, writers: HostWriters) -> Result<HostPorts, String> {
        let node = node(prefix, role)?;
        let s = services(&node, prefix)?;
        Ok(HostPorts {
            command: writer(&s.command, "command publisher")?,
            state: Gated::new(s.state.subscriber_builder().create().map_err(|e| err("state subscriber", e))?, Allowed::First),
            telemetry: Gated::new(
                s.telemetry.subscriber_builder().buffer_size(TELEMETRY_BUFFER).create().map_err(|e| err("telemetry subscriber", e))?,
                Allowed::First,
            ),
            wakeup: s.wakeup.listener_builder().create().map_err(|e| err("wakeup listener", e))?,
            handpiece: Gated::new(s.handpiece.subscriber_builder().buffer_size(1).create().map_err(|e| err("handpiece subscriber", e))?, writers.handpiece),
            cycle: writer(&s.cycle, "cycle publisher")?,
            constraint: Gated::new(s.constraint.subscriber_builder().buffer_size(4).create().map_err(|e| err("constraint subscriber", e))?, writers.constraint),
            _services: s,
            _node: node,
        })
    }

    /// This host's command publisher id, for the target's gate.
    pub fn command_publisher_id(&self) -> u128 {
        self.command.id().value()
    }

    /// The newest handpiece sample from the run's handpiece process, if one arrived since the last call.
    pub fn latest_handpiece(&self) -> Result<Option<HandpieceSample>, String> {
        self.handpiece.latest("receiving handpiece")
    }

    pub fn publish_cycle(&self, c: &HostCycle) -> Result<(), String> {
        send(&self.cycle, c, "publishing cycle")
    }

    /// The oldest drawn constraint from the run's live view not yet taken, if any (others are
    /// refused and counted).
    pub fn take_constraint(&self) -> Result<Option<DrawnConstraint>, String> {
        self.constraint.next("receiving constraint")
    }

    /// Waits up to `timeout` for the target's wake-up; true if it came. A signal ends the
    /// wait early (false), so the caller can handle it.
    pub fn wait_wakeup(&self, timeout: Duration) -> Result<bool, String> {
        wait_on(&self.wakeup, timeout)
    }

    /// The newest state from the run's target, if one arrived since the last call.
    pub fn latest_state(&self) -> Result<Option<State>, String> {
        self.state.latest("receiving state")
    }

    pub fn publish(&self, c: &Command) -> Result<(), String> {
        send(&self.command, c, "publishing command")
    }

    /// Every telemetry block from the run's target received since the last call, oldest first.
    pub fn drain_telemetry(&self, f: impl FnMut(&TelemetryBlock)) -> Result<(), String> {
        self.telemetry.each("receiving telemetry", f)
    }

    /// Samples refused on each service the host reads: state, telemetry, handpiece, constraint.
    pub fn foreign_counts(&self) -> [u64; 4] {
        [self.state.foreign(), self.telemetry.foreign(), self.handpiece.foreign(), self.constraint.foreign()]
    }
}

/// The handpiece process's ends: it publishes the devices' state and reads the target's
/// (for the host's heartbeat to the devices and the spindle command).
pub struct HandpiecePorts {
    handpiece: Pub<HandpieceSample>,
    can: Pub<CanFrame>,
    state: Gated<State>,
    _services: Services,
    _node: Node<ipc::Service>,
}

impl HandpiecePorts {
    pub fn open(prefix: &str, role: &str) -> Result<HandpiecePorts, String> {
        let node = node(prefix, role)?;
        let s = services(&node, prefix)?;
        Ok(HandpiecePorts {
            handpiece: writer(&s.handpiece, "handpiece publisher")?,
            can: writer(&s.can, "can publisher")?,
            state: Gated::new(s.state.subscriber_builder().create().map_err(|e| err("state subscriber", e))?, Allowed::First),
            _services: s,
            _node: node,
        })
    }

    /// This process's handpiece publisher id, for the target's and the host's gates.
    pub fn publisher_id(&self) -> u128 {
        self.handpiece.id().value()
    }

    pub fn publish(&self, h: &HandpieceSample) -> Result<(), String> {
        send(&self.handpiece, h, "publishing handpiece")
    }

    /// One frame seen on the bus, for the readers' log.
    pub fn publish_can(&self, f: &CanFrame) -> Result<(), String> {
        send(&self.can, f, "publishing can")
    }

    /// The newest state from the run's target, if one arrived since the last call.
    pub fn latest_state(&self) -> Result<Option<State>, String> {
        self.state.latest("receiving state")
    }
}

/// A reader's ends (the live view, a recorder, a tool): it reads the state, the telemetry, the
/// host's cycles and the handpiece, wakes with the host, and may send a drawn constraint to
/// the host. It never commands the robot, and a reader attached when a run ends does not
/// change how the run ends.
pub struct ReaderPorts {
    state: Gated<State>,
    telemetry: Gated<TelemetryBlock>,
    wakeup: Listener<ipc::Service>,
    cycle: Gated<HostCycle>,
    handpiece: Gated<HandpieceSample>,
    can: Gated<CanFrame>,
    command: Gated<Command>,
    workpiece: Gated<WorkpieceBlocks>,
    constraint: Option<Pub<DrawnConstraint>>,
    drawings: Option<Gated<DrawnConstraint>>,
    _services: Services,
    _node: Node<ipc::Service>,
}

impl ReaderPorts {
    /// With `draws`, this reader is the run's one source of drawn constraints.
    pub fn open(prefix: &str, role: &str, draws: bool) -> Result<ReaderPorts, String> {
        let node = node(prefix, role)?;
        let s = services(&node, prefix)?;
        let constraint = if draws { Some(writer(&s.constraint, "constraint publisher")?) } else { None };
        Ok(ReaderPorts {
            state: Gated::new(s.state.subscriber_builder().create().map_err(|e| err("state subscriber", e))?, Allowed::First),
            telemetry: Gated::new(
                s.telemetry.subscriber_builder().buffer_size(TELEMETRY_BUFFER).create().map_err(|e| err("telemetry subscriber", e))?,
                Allowed::First,
            ),
            wakeup: s.wakeup.listener_builder().create().map_err(|e| err("wakeup listener", e))?,
            cycle: Gated::new(s.cycle.subscriber_builder().buffer_size(CYCLE_BUFFER).create().map_err(|e| err("cycle subscriber", e))?, Allowed::First),
            handpiece: Gated::new(s.handpiece.subscriber_builder().create().map_err(|e| err("handpiece subscriber", e))?, Allowed::First),
            can: Gated::new(s.can.subscriber_builder().buffer_size(CAN_BUFFER).create().map_err(|e| err("can subscriber", e))?, Allowed::First),
            command: Gated::new(s.command.subscriber_builder().buffer_size(COMMAND_BUFFER).create().map_err(|e| err("command subscriber", e))?, Allowed::First),
            workpiece: Gated::new(
                s.workpiece.subscriber_builder().buffer_size(WORKPIECE_BUFFER).create().map_err(|e| err("workpiece subscriber", e))?,
                Allowed::First,
            ),
            constraint,
            drawings: None,
            _services: s,
            _node: node,
        })
    }

    /// Subscribes to the drawings sent to the host (the recorder: it draws the constraint the
    /// host swaps in); the service admits two such readers beside the host (the recorder and
    /// the Foxglove viewer).
    pub fn watch_drawings(&mut self) -> Result<(), String> {
        let sub = self._services.constraint.subscriber_builder().buffer_size(4).create().map_err(|e| err("constraint subscriber", e))?;
        self.drawings = Some(Gated::new(sub, Allowed::First));
        Ok(())
    }

    /// The oldest drawing not yet taken (None also when not watching).
    pub fn take_drawing(&self) -> Result<Option<DrawnConstraint>, String> {
        match &self.drawings {
            Some(d) => d.next("receiving constraint"),
            None => Ok(None),
        }
    }

    pub fn latest_state(&self) -> Result<Option<State>, String> {
        self.state.latest("receiving state")
    }

    /// As [`HostPorts::wait_wakeup`].
    pub fn wait_wakeup(&self, timeout: Duration) -> Result<bool, String> {
        wait_on(&self.wakeup, timeout)
    }

    /// Every telemetry block received since the last call, oldest first.
    pub fn drain_telemetry(&self, f: impl FnMut(&TelemetryBlock)) -> Result<(), String> {
        self.telemetry.each("receiving telemetry", f)
    }

    pub fn latest_cycle(&self) -> Result<Option<HostCycle>, String> {
        self.cycle.latest("receiving cycle")
    }

    /// Every host cycle received since the last call, oldest first.
    pub fn drain_cycles(&self, f: impl FnMut(&HostCycle)) -> Result<(), String> {
        self.cycle.each("receiving cycle", f)
    }

    /// Every command sent since the last call, oldest first (as sent: the target validates).
    pub fn drain_commands(&self, f: impl FnMut(&Command)) -> Result<(), String> {
        self.command.each("receiving command", f)
    }

    /// Every CAN frame received since the last call, oldest first.
    pub fn drain_can(&self, f: impl FnMut(&CanFrame)) -> Result<(), String> {
        self.can.each("receiving can", f)
    }

    /// Every workpiece sample received since the last call, oldest first.
    pub fn drain_workpiece(&self, f: impl FnMut(&WorkpieceBlocks)) -> Result<(), String> {
        self.workpiece.each("receiving workpiece", f)
    }

    pub fn latest_handpiece(&self) -> Result<Option<HandpieceSample>, String> {
        self.handpiece.latest("receiving handpiece")
    }

    /// This reader's constraint publisher id (None: it does not draw), for the host's gate.
    pub fn constraint_publisher_id(&self) -> Option<u128> {
        self.constraint.as_ref().map(|p| p.id().value())
    }

    pub fn publish_constraint(&self, c: &DrawnConstraint) -> Result<(), String> {
        match &self.constraint {
            Some(p) => send(p, c, "publishing constraint"),
            None => Err("DPM: this reader was opened without the right to draw".into()),
        }
    }
}

/// The DPM as the tick driver's link: the target's ends of the iceoryx2 services.
impl Link for &TargetPorts {
    #[inline]
    fn latest_hand(&mut self) -> Result<Option<HandInput>, String> {
        TargetPorts::latest_hand(self)
    }

    #[inline]
    fn latest_handpiece(&mut self) -> Result<Option<HandpieceSample>, String> {
        TargetPorts::latest_handpiece(self)
    }

    #[inline]
    fn receive_commands(&mut self, _tick: u64, f: impl FnMut(Option<&Command>)) -> Result<(), String> {
        TargetPorts::receive_commands(self, f)
    }

    #[inline]
    fn publish_state(&mut self, state: &State) -> Result<(), String> {
        TargetPorts::publish_state(self, state)
    }

    #[inline]
    fn publish_telemetry(&mut self, block: &TelemetryBlock) -> Result<(), String> {
        TargetPorts::publish_telemetry(self, block)
    }

    #[inline]
    fn wake_host(&mut self) -> Result<(), String> {
        TargetPorts::wake_host(self)
    }

    #[inline]
    fn between_ticks<R: Rig>(&mut self, rig: &mut R, state: &State) {
        self.feed_workpiece(rig, state, false);
    }
}
