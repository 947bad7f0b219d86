//! The dual-ported memory over iceoryx2 (docs/architecture.md §4).
//!
//! Nine services under a per-run prefix: `command` (host → target), `state` and `telemetry`
//! (target → host and readers), the `wakeup` event, `handpiece` (handpiece process → target,
//! host and readers: the CAN devices' state, which the target acts on itself), `cycle` (host →
//! readers: what each host cycle decided), `constraint` (live view → host: a drawn curve),
//! `hand` (live view or script → target: the simulated operator's hand of eq. 5.49, not part
//! of the robot's command; a real rig ignores it), and `can` (handpiece process → readers: every
//! frame on its bus, for the log). The prefix is also iceoryx2's file prefix, so the
//! shared-memory files of one run carry its name and two runs can never meet. Publish–
//! subscribe with a buffer of one and safe overflow is "latest value" memory: each sample is a
//! whole snapshot, so no read is ever torn, and a slow reader never blocks the target.

use crate::tick::hand_input::HandInput;
use crate::tick::handpiece_input::HandpieceSample;
use crate::wire::layout::{CanFrame, Command, DrawnConstraint, HostCycle, State, TelemetryBlock};
use core::time::Duration;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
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

fn err(what: &str, e: impl core::fmt::Debug) -> String {
    format!("DPM: {what}: {e:?}")
}

type Sub<T> = Subscriber<ipc::Service, T, ()>;
type Pub<T> = Publisher<ipc::Service, T, ()>;

/// Hands every sample received since the last call to `f`, oldest first.
#[inline]
fn drain<T: core::fmt::Debug + ZeroCopySend>(sub: &Sub<T>, what: &str, mut f: impl FnMut(&T)) -> Result<(), String> {
    while let Some(sample) = sub.receive().map_err(|e| err(what, e))? {
        f(&sample);
    }
    Ok(())
}

/// The newest sample received since the last call, if any.
#[inline]
fn latest<T: core::fmt::Debug + ZeroCopySend + Copy>(sub: &Sub<T>, what: &str) -> Result<Option<T>, String> {
    let mut last = None;
    drain(sub, what, |s| last = Some(*s))?;
    Ok(last)
}

#[inline]
fn send<T: core::fmt::Debug + ZeroCopySend + Copy>(publisher: &Pub<T>, value: &T, what: &str) -> Result<(), String> {
    publisher.send_copy(*value).map(|_| ()).map_err(|e| err(what, e))
}

/// Longest run prefix (it names files, and iceoryx2 bounds a file name's length).
pub const PREFIX_CHARS_MAX: usize = 48;

/// Checks a run prefix: it names files, so letters, digits and '-' only ('_' separates the
/// prefix from iceoryx2's own part of a file name, so no prefix can be the start of another).
pub fn check_prefix(prefix: &str) -> Result<(), String> {
    if prefix.is_empty() || prefix.len() > PREFIX_CHARS_MAX || !prefix.chars().all(|c| c.is_ascii_alphanumeric() || c == '-') {
        return Err(format!("DPM prefix {prefix:?}: use 1 to {PREFIX_CHARS_MAX} letters, digits or '-'"));
    }
    Ok(())
}

/// The iceoryx2 configuration of a run: the default one with the run's file prefix.
pub fn iox_config(prefix: &str) -> Result<Config, String> {
    check_prefix(prefix)?;
    let mut cfg = Config::default();
    cfg.global.prefix = FileName::new(file_prefix(prefix).as_bytes()).map_err(|e| err("file prefix", e))?;
    Ok(cfg)
}

/// The file-name prefix of a run's shared-memory and bookkeeping files.
pub fn file_prefix(prefix: &str) -> String {
    format!("knee_{prefix}_")
}

/// Removes what crashed processes of this run's prefix left behind.
pub fn cleanup_dead_nodes(prefix: &str) -> Result<usize, String> {
    let cfg = iox_config(prefix)?;
    let mut removed = 0;
    Node::<ipc::Service>::list(&cfg, |state| {
        if let NodeState::<ipc::Service>::Dead(view) = state {
            if view.try_remove_stale_resources().is_ok() {
                removed += 1;
            }
        }
        CallbackProgression::Continue
    })
    .map_err(|e| err("listing nodes", e))?;
    Ok(removed)
}

/// Where iceoryx2 keeps a run's files: shared memory and its own bookkeeping.
const RUN_FILE_DIRS: [&str; 2] = ["/dev/shm", "/tmp/iceoryx2"];

/// Every file of a run (by its prefix) in iceoryx2's directories.
pub fn run_files(prefix: &str) -> Result<Vec<std::path::PathBuf>, String> {
    check_prefix(prefix)?;
    let fp = file_prefix(prefix);
    let mut found = vec![];
    let mut stack: Vec<std::path::PathBuf> = RUN_FILE_DIRS.iter().map(Into::into).collect();
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if e.file_name().to_string_lossy().starts_with(&fp) {
                found.push(p);
            }
        }
    }
    Ok(found)
}

/// After a run, removes what iceoryx2 leaves of it (dead nodes' resources and the run's
/// management segment). Refuses while a node of the run is still alive.
pub fn remove_run_files(prefix: &str) -> Result<usize, String> {
    cleanup_dead_nodes(prefix)?;
    let cfg = iox_config(prefix)?;
    let mut alive = 0;
    Node::<ipc::Service>::list(&cfg, |state| {
        // Only a node known to be dead is not attached: one being created (undefined) or
        // another user's (inaccessible) may be alive.
        if !matches!(state, NodeState::<ipc::Service>::Dead(_)) {
            alive += 1;
        }
        CallbackProgression::Continue
    })
    .map_err(|e| err("listing nodes", e))?;
    if alive > 0 {
        return Err(format!("DPM {prefix}: {alive} process(es) of the run are still attached; stop them first"));
    }
    let files = run_files(prefix)?;
    for f in &files {
        std::fs::remove_file(f).map_err(|e| format!("DPM: removing {}: {e}", f.display()))?;
    }
    Ok(files.len())
}

/// Prefixes of runs whose files are still here but none of whose processes is alive (a
/// crashed run), after removing their files. Runs with a live process are left alone.
pub fn clean_stale_runs() -> Result<Vec<String>, String> {
    let mut prefixes = std::collections::BTreeSet::new();
    let mut stack: Vec<std::path::PathBuf> = RUN_FILE_DIRS.iter().map(Into::into).collect();
    while let Some(dir) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        for e in entries.flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else if let Some(rest) = e.file_name().to_string_lossy().strip_prefix("knee_") {
                if let Some((prefix, _)) = rest.split_once('_') {
                    if check_prefix(prefix).is_ok() {
                        prefixes.insert(prefix.to_string());
                    }
                }
            }
        }
    }
    let mut cleaned = vec![];
    for prefix in prefixes {
        if remove_run_files(&prefix).is_ok() {
            cleaned.push(prefix);
        }
    }
    Ok(cleaned)
}

struct Services {
    command: PubSubFactory<Command>,
    state: PubSubFactory<State>,
    telemetry: PubSubFactory<TelemetryBlock>,
    wakeup: iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
    hand: PubSubFactory<HandInput>,
    handpiece: PubSubFactory<HandpieceSample>,
    cycle: PubSubFactory<HostCycle>,
    constraint: PubSubFactory<DrawnConstraint>,
    can: PubSubFactory<CanFrame>,
}

/// Readers other than the host and the target a run may have (live view, recorder, tools).
pub const MAX_READERS: usize = 4;

fn node(prefix: &str, role: &str) -> Result<Node<ipc::Service>, String> {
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
        if let Ok(meta) = std::fs::metadata(&f) {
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

type PubSubFactory<T> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;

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

fn services(node: &Node<ipc::Service>, prefix: &str) -> Result<Services, String> {
    // Both sides ask for the same settings, so either may create the services.
    // A few deep, so no command (a rogue's included) is lost unseen between two ticks: the
    // target validates each and applies the newest valid one.
    // Readers (a recorder) may subscribe too: they log what was sent, the target alone acts.
    let command = pub_sub(node, prefix, PubSub { name: "command", buffer: COMMAND_BUFFER, history: 0, publishers: 4, subscribers: 2 + MAX_READERS })?;
    let state = pub_sub(node, prefix, PubSub { name: "state", buffer: 1, history: 1, publishers: 1, subscribers: 2 + MAX_READERS })?;
    let telemetry = pub_sub(node, prefix, PubSub { name: "telemetry", buffer: TELEMETRY_BUFFER, history: 0, publishers: 1, subscribers: 1 + MAX_READERS })?;
    let wakeup = node
        .service_builder(&service_name(prefix, "wakeup")?)
        .event()
        .max_notifiers(2)
        .max_listeners(1 + MAX_READERS)
        .open_or_create()
        .map_err(|e| err("wakeup event", e))?;
    // Latest value: the target wants where the hand is now, not where it was.
    let hand = pub_sub(node, prefix, PubSub { name: "hand", buffer: 1, history: 1, publishers: 2, subscribers: 2 })?;
    // Latest value, one publisher: the handpiece process is the only voice of the devices.
    let handpiece = pub_sub(node, prefix, PubSub { name: "handpiece", buffer: 1, history: 1, publishers: 1, subscribers: 2 + MAX_READERS })?;
    // A few deep: a recorder logs every cycle, the live view takes the newest.
    let cycle = pub_sub(node, prefix, PubSub { name: "cycle", buffer: CYCLE_BUFFER, history: 1, publishers: 1, subscribers: MAX_READERS })?;
    // Every frame on the handpiece's bus, for the readers' log (the bus may allow one reader only).
    let can = pub_sub(node, prefix, PubSub { name: "can", buffer: CAN_BUFFER, history: 0, publishers: 1, subscribers: MAX_READERS })?;
    // A few deep: a drawing is an event, not a latest value the host may skip.
    let constraint = pub_sub(node, prefix, PubSub { name: "constraint", buffer: 4, history: 0, publishers: 1, subscribers: 1 })?;
    Ok(Services { command, state, telemetry, wakeup, hand, handpiece, cycle, constraint, can })
}

/// The target's ends of the DPM.
pub struct TargetPorts {
    command: Subscriber<ipc::Service, Command, ()>,
    state: Publisher<ipc::Service, State, ()>,
    telemetry: Publisher<ipc::Service, TelemetryBlock, ()>,
    wakeup: Notifier<ipc::Service>,
    hand: Subscriber<ipc::Service, HandInput, ()>,
    handpiece: Subscriber<ipc::Service, HandpieceSample, ()>,
    _services: Services,
    _node: Node<ipc::Service>,
}

impl TargetPorts {
    pub fn open(prefix: &str) -> Result<TargetPorts, String> {
        let node = node(prefix, "knee-target")?;
        let s = services(&node, prefix)?;
        Ok(TargetPorts {
            command: s.command.subscriber_builder().buffer_size(COMMAND_BUFFER).create().map_err(|e| err("command subscriber", e))?,
            state: s.state.publisher_builder().create().map_err(|e| err("state publisher", e))?,
            telemetry: s.telemetry.publisher_builder().create().map_err(|e| err("telemetry publisher", e))?,
            wakeup: s.wakeup.notifier_builder().create().map_err(|e| err("wakeup notifier", e))?,
            hand: s.hand.subscriber_builder().buffer_size(1).create().map_err(|e| err("hand subscriber", e))?,
            handpiece: s.handpiece.subscriber_builder().buffer_size(1).create().map_err(|e| err("handpiece subscriber", e))?,
            _services: s,
            _node: node,
        })
    }

    /// The newest handpiece sample, if one arrived since the last call (unvalidated).
    #[inline]
    pub fn latest_handpiece(&self) -> Result<Option<HandpieceSample>, String> {
        latest(&self.handpiece, "receiving handpiece")
    }

    /// Hands every command received since the last call to `f`, oldest first.
    #[inline]
    pub fn receive_commands(&self, f: impl FnMut(&Command)) -> Result<(), String> {
        drain(&self.command, "receiving command", f)
    }

    /// The newest hand sample, if one arrived since the last call (unvalidated).
    #[inline]
    pub fn latest_hand(&self) -> Result<Option<HandInput>, String> {
        latest(&self.hand, "receiving hand")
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
        Ok(CommandWriter { command: s.command.publisher_builder().create().map_err(|e| err("command publisher", e))?, _services: s, _node: node })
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
        Ok(HandWriter { hand: s.hand.publisher_builder().create().map_err(|e| err("hand publisher", e))?, _services: s, _node: node })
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

/// The host's ends of the DPM.
pub struct HostPorts {
    command: Pub<Command>,
    state: Subscriber<ipc::Service, State, ()>,
    telemetry: Subscriber<ipc::Service, TelemetryBlock, ()>,
    wakeup: Listener<ipc::Service>,
    handpiece: Sub<HandpieceSample>,
    cycle: Pub<HostCycle>,
    constraint: Sub<DrawnConstraint>,
    _services: Services,
    _node: Node<ipc::Service>,
}

impl HostPorts {
    pub fn open(prefix: &str, role: &str) -> Result<HostPorts, String> {
        let node = node(prefix, role)?;
        let s = services(&node, prefix)?;
        Ok(HostPorts {
            command: s.command.publisher_builder().create().map_err(|e| err("command publisher", e))?,
            state: s.state.subscriber_builder().create().map_err(|e| err("state subscriber", e))?,
            telemetry: s.telemetry.subscriber_builder().buffer_size(TELEMETRY_BUFFER).create().map_err(|e| err("telemetry subscriber", e))?,
            wakeup: s.wakeup.listener_builder().create().map_err(|e| err("wakeup listener", e))?,
            handpiece: s.handpiece.subscriber_builder().buffer_size(1).create().map_err(|e| err("handpiece subscriber", e))?,
            cycle: s.cycle.publisher_builder().create().map_err(|e| err("cycle publisher", e))?,
            constraint: s.constraint.subscriber_builder().buffer_size(4).create().map_err(|e| err("constraint subscriber", e))?,
            _services: s,
            _node: node,
        })
    }

    /// The newest handpiece sample, if one arrived since the last call.
    pub fn latest_handpiece(&self) -> Result<Option<HandpieceSample>, String> {
        latest(&self.handpiece, "receiving handpiece")
    }

    pub fn publish_cycle(&self, c: &HostCycle) -> Result<(), String> {
        send(&self.cycle, c, "publishing cycle")
    }

    /// The oldest drawn constraint not yet taken, if any.
    pub fn take_constraint(&self) -> Result<Option<DrawnConstraint>, String> {
        Ok(self.constraint.receive().map_err(|e| err("receiving constraint", e))?.map(|s| *s))
    }

    /// Waits up to `timeout` for the target's wake-up; true if it came. A signal ends the
    /// wait early (false), so the caller can handle it.
    pub fn wait_wakeup(&self, timeout: Duration) -> Result<bool, String> {
        wait_on(&self.wakeup, timeout)
    }

    /// The newest state, if one arrived since the last call.
    pub fn latest_state(&self) -> Result<Option<State>, String> {
        latest(&self.state, "receiving state")
    }

    pub fn publish(&self, c: &Command) -> Result<(), String> {
        send(&self.command, c, "publishing command")
    }

    /// Every telemetry block received since the last call, oldest first.
    pub fn drain_telemetry(&self, f: impl FnMut(&TelemetryBlock)) -> Result<(), String> {
        drain(&self.telemetry, "receiving telemetry", f)
    }
}

/// The handpiece process's ends: it publishes the devices' state and reads the target's
/// (for the host's heartbeat to the devices and the spindle command).
pub struct HandpiecePorts {
    handpiece: Pub<HandpieceSample>,
    can: Pub<CanFrame>,
    state: Sub<State>,
    _services: Services,
    _node: Node<ipc::Service>,
}

impl HandpiecePorts {
    pub fn open(prefix: &str, role: &str) -> Result<HandpiecePorts, String> {
        let node = node(prefix, role)?;
        let s = services(&node, prefix)?;
        Ok(HandpiecePorts {
            handpiece: s.handpiece.publisher_builder().create().map_err(|e| err("handpiece publisher", e))?,
            can: s.can.publisher_builder().create().map_err(|e| err("can publisher", e))?,
            state: s.state.subscriber_builder().create().map_err(|e| err("state subscriber", e))?,
            _services: s,
            _node: node,
        })
    }

    pub fn publish(&self, h: &HandpieceSample) -> Result<(), String> {
        send(&self.handpiece, h, "publishing handpiece")
    }

    /// One frame seen on the bus, for the readers' log.
    pub fn publish_can(&self, f: &CanFrame) -> Result<(), String> {
        send(&self.can, f, "publishing can")
    }

    /// The newest state, if one arrived since the last call.
    pub fn latest_state(&self) -> Result<Option<State>, String> {
        latest(&self.state, "receiving state")
    }
}

/// A reader's ends (the live view, a recorder, a tool): it reads the state, the telemetry, the
/// host's cycles and the handpiece, wakes with the host, and may send a drawn constraint to
/// the host. It never commands the robot, and a reader attached when a run ends does not
/// change how the run ends.
pub struct ReaderPorts {
    state: Sub<State>,
    telemetry: Sub<TelemetryBlock>,
    wakeup: Listener<ipc::Service>,
    cycle: Sub<HostCycle>,
    handpiece: Sub<HandpieceSample>,
    can: Sub<CanFrame>,
    command: Sub<Command>,
    constraint: Option<Pub<DrawnConstraint>>,
    _services: Services,
    _node: Node<ipc::Service>,
}

impl ReaderPorts {
    /// With `draws`, this reader is the run's one source of drawn constraints.
    pub fn open(prefix: &str, role: &str, draws: bool) -> Result<ReaderPorts, String> {
        let node = node(prefix, role)?;
        let s = services(&node, prefix)?;
        let constraint = if draws {
            Some(s.constraint.publisher_builder().create().map_err(|e| err("constraint publisher", e))?)
        } else {
            None
        };
        Ok(ReaderPorts {
            state: s.state.subscriber_builder().create().map_err(|e| err("state subscriber", e))?,
            telemetry: s.telemetry.subscriber_builder().buffer_size(TELEMETRY_BUFFER).create().map_err(|e| err("telemetry subscriber", e))?,
            wakeup: s.wakeup.listener_builder().create().map_err(|e| err("wakeup listener", e))?,
            cycle: s.cycle.subscriber_builder().buffer_size(CYCLE_BUFFER).create().map_err(|e| err("cycle subscriber", e))?,
            handpiece: s.handpiece.subscriber_builder().create().map_err(|e| err("handpiece subscriber", e))?,
            can: s.can.subscriber_builder().buffer_size(CAN_BUFFER).create().map_err(|e| err("can subscriber", e))?,
            command: s.command.subscriber_builder().buffer_size(COMMAND_BUFFER).create().map_err(|e| err("command subscriber", e))?,
            constraint,
            _services: s,
            _node: node,
        })
    }

    pub fn latest_state(&self) -> Result<Option<State>, String> {
        latest(&self.state, "receiving state")
    }

    /// As [`HostPorts::wait_wakeup`].
    pub fn wait_wakeup(&self, timeout: Duration) -> Result<bool, String> {
        wait_on(&self.wakeup, timeout)
    }

    /// Every telemetry block received since the last call, oldest first.
    pub fn drain_telemetry(&self, f: impl FnMut(&TelemetryBlock)) -> Result<(), String> {
        drain(&self.telemetry, "receiving telemetry", f)
    }

    pub fn latest_cycle(&self) -> Result<Option<HostCycle>, String> {
        latest(&self.cycle, "receiving cycle")
    }

    /// Every host cycle received since the last call, oldest first.
    pub fn drain_cycles(&self, f: impl FnMut(&HostCycle)) -> Result<(), String> {
        drain(&self.cycle, "receiving cycle", f)
    }

    /// Every command sent since the last call, oldest first (as sent: the target validates).
    pub fn drain_commands(&self, f: impl FnMut(&Command)) -> Result<(), String> {
        drain(&self.command, "receiving command", f)
    }

    /// Every CAN frame received since the last call, oldest first.
    pub fn drain_can(&self, f: impl FnMut(&CanFrame)) -> Result<(), String> {
        drain(&self.can, "receiving can", f)
    }

    pub fn latest_handpiece(&self) -> Result<Option<HandpieceSample>, String> {
        latest(&self.handpiece, "receiving handpiece")
    }

    pub fn publish_constraint(&self, c: &DrawnConstraint) -> Result<(), String> {
        match &self.constraint {
            Some(p) => send(p, c, "publishing constraint"),
            None => Err("DPM: this reader was opened without the right to draw".into()),
        }
    }
}
