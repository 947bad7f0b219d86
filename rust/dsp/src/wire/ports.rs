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

use crate::drive::driver::Link;
use crate::wire::layout::{
    CanFrame, Command, DrawnConstraint, HandInput, HandpieceSample, HostCycle, State, TelemetryBlock, WorkpieceBlocks, WORKPIECE_MAX_BLOCKS,
};
use core::cell::RefCell;
use core::time::Duration;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use knee_hal::Rig;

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

fn err(what: &str, e: impl core::fmt::Debug) -> String {
    format!("DPM: {what}: {e:?}")
}

type Sub<T> = Subscriber<ipc::Service, T, ()>;
type Pub<T> = Publisher<ipc::Service, T, ()>;

#[inline]
fn send<T: core::fmt::Debug + ZeroCopySend + Copy>(publisher: &Pub<T>, value: &T, what: &str) -> Result<(), String> {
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
struct Gated<T: core::fmt::Debug + ZeroCopySend + 'static> {
    sub: Sub<T>,
    gate: Gate,
}

impl<T: core::fmt::Debug + ZeroCopySend + Copy + 'static> Gated<T> {
    fn new(sub: Sub<T>, allowed: Allowed) -> Gated<T> {
        Gated { sub, gate: Gate::new(allowed) }
    }

    /// Hands every sample received since the last call to `f`, oldest first: `Some` when its
    /// publisher is admitted, `None` (counted) when not.
    #[inline]
    fn drain(&self, what: &str, mut f: impl FnMut(Option<&T>)) -> Result<(), String> {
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
    fn each(&self, what: &str, mut f: impl FnMut(&T)) -> Result<(), String> {
        self.drain(what, |s| {
            if let Some(s) = s {
                f(s)
            }
        })
    }

    /// The oldest admitted sample not yet taken, if any (refused ones on the way are counted).
    fn next(&self, what: &str) -> Result<Option<T>, String> {
        while let Some(sample) = self.sub.receive().map_err(|e| err(what, e))? {
            if self.gate.admits(sample.header().publisher_id().value()) {
                return Ok(Some(*sample));
            }
        }
        Ok(None)
    }

    /// The newest admitted sample since the last call, if any.
    #[inline]
    fn latest(&self, what: &str) -> Result<Option<T>, String> {
        let mut last = None;
        self.drain(what, |s| {
            if let Some(s) = s {
                last = Some(*s);
            }
        })?;
        Ok(last)
    }

    /// Samples refused so far.
    fn foreign(&self) -> u64 {
        self.gate.foreign.get()
    }
}

pub use crate::tick::limits::PREFIX_CHARS_MAX;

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

/// How deep below a root the walk looks (iceoryx2 nests two levels) and how many entries it
/// reads in all: whatever else lies there, the walk ends.
const WALK_DEPTH_MAX: usize = 4;
const WALK_ENTRIES_MAX: usize = 200_000;

/// Regular files under `roots` whose name starts with `file_prefix` and that this user owns.
/// `/dev/shm` and `/tmp` are writable by every user, and the cleanup may run as root: the walk
/// never follows a symbolic link (not to a file, not to a folder), never enters a folder
/// another user owns, and reads a bounded number of entries, so a planted link, loop or
/// deep tree can neither redirect it nor keep it from ending.
fn files_of(roots: &[&std::path::Path], file_prefix: &str, mut f: impl FnMut(&std::path::Path, &std::ffi::OsStr)) {
    use std::os::unix::fs::MetadataExt;
    // SAFETY: geteuid takes nothing and cannot fail.
    let uid = unsafe { libc::geteuid() };
    let mut budget = WALK_ENTRIES_MAX;
    let mut stack: Vec<(std::path::PathBuf, usize)> = roots.iter().map(|r| (r.to_path_buf(), 0)).collect();
    while let Some((dir, depth)) = stack.pop() {
        // The folder itself must not be a link (a root included) and must be this user's or
        // root's (the shared /dev/shm and /tmp/iceoryx2 made by another run's user are root's
        // or sticky and still read-only to us for what is not ours).
        let Ok(meta) = std::fs::symlink_metadata(&dir) else { continue };
        if !meta.file_type().is_dir() || (meta.uid() != uid && meta.uid() != 0 && depth > 0) {
            continue;
        }
        let Ok(entries) = std::fs::read_dir(&dir) else { continue };
        for e in entries.flatten() {
            if budget == 0 {
                return;
            }
            budget -= 1;
            let Ok(kind) = e.file_type() else { continue }; // lstat: a link is a link
            if kind.is_dir() {
                if depth + 1 < WALK_DEPTH_MAX {
                    stack.push((e.path(), depth + 1));
                }
            } else if kind.is_file() && e.file_name().to_string_lossy().starts_with(file_prefix) && e.metadata().is_ok_and(|m| m.uid() == uid) {
                f(&e.path(), &e.file_name());
            }
        }
    }
}

/// Every file of a run (by its prefix) in iceoryx2's directories: see [`files_of`].
pub fn run_files(prefix: &str) -> Result<Vec<std::path::PathBuf>, String> {
    run_files_in(&RUN_FILE_DIRS.map(std::path::Path::new), prefix)
}

/// As [`run_files`], under other roots (tests plant files there).
pub fn run_files_in(roots: &[&std::path::Path], prefix: &str) -> Result<Vec<std::path::PathBuf>, String> {
    check_prefix(prefix)?;
    let mut found = vec![];
    files_of(roots, &file_prefix(prefix), |p, _| found.push(p.to_path_buf()));
    Ok(found)
}

/// Removes `files` if each is still a regular file of this user (checked again right before:
/// a file swapped for a link in between is left alone).
fn remove_files(files: &[std::path::PathBuf]) -> Result<usize, String> {
    use std::os::unix::fs::MetadataExt;
    // SAFETY: geteuid takes nothing and cannot fail.
    let uid = unsafe { libc::geteuid() };
    let mut removed = 0;
    for f in files {
        match std::fs::symlink_metadata(f) {
            Ok(m) if m.file_type().is_file() && m.uid() == uid => {
                std::fs::remove_file(f).map_err(|e| format!("DPM: removing {}: {e}", f.display()))?;
                removed += 1;
            }
            _ => {}
        }
    }
    Ok(removed)
}

/// Run prefixes named by files under `roots` (`knee_<prefix>_…`, this user's regular files).
pub fn run_prefixes_in(roots: &[&std::path::Path]) -> std::collections::BTreeSet<String> {
    let mut prefixes = std::collections::BTreeSet::new();
    files_of(roots, "knee_", |_, name| {
        if let Some((prefix, _)) = name.to_string_lossy().strip_prefix("knee_").and_then(|r| r.split_once('_')) {
            if check_prefix(prefix).is_ok() {
                prefixes.insert(prefix.to_string());
            }
        }
    });
    prefixes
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
    remove_files(&run_files(prefix)?)
}

/// Prefixes of runs whose files are still here but none of whose processes is alive (a
/// crashed run), after removing their files. Runs with a live process are left alone.
pub fn clean_stale_runs() -> Result<Vec<String>, String> {
    let mut cleaned = vec![];
    for prefix in run_prefixes_in(&RUN_FILE_DIRS.map(std::path::Path::new)) {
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
    workpiece: PubSubFactory<WorkpieceBlocks>,
}

/// Readers other than the host and the target a run may have (live view, recorder, Foxglove
/// viewer, and tools or observers beside them).
pub const MAX_READERS: usize = 6;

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

#[cfg(test)]
mod cleanup_tests {
    use super::*;
    use std::os::unix::fs::symlink;
    use std::path::Path;

    /// A private root with what a hostile user could plant in /dev/shm or /tmp/iceoryx2.
    #[test]
    fn the_walk_finds_only_this_runs_regular_files_and_always_ends() {
        let root = std::env::temp_dir().join(format!("knee-walk-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let shm = root.join("shm");
        let outside = root.join("outside");
        std::fs::create_dir_all(&shm).unwrap();
        std::fs::create_dir_all(&outside).unwrap();
        let ours = shm.join("knee_pfx_1234.data");
        std::fs::write(&ours, b"ours").unwrap();
        // A link named as ours, to a file that must survive; a link to a folder; a loop.
        let victim = outside.join("knee_pfx_victim");
        std::fs::write(&victim, b"not the run's").unwrap();
        symlink(&victim, shm.join("knee_pfx_link")).unwrap();
        symlink(&outside, shm.join("to_outside")).unwrap();
        symlink(&shm, shm.join("loop")).unwrap();
        // Another run's prefix that starts like ours, a folder and a FIFO named as ours.
        std::fs::write(shm.join("knee_pfxx_other"), b"").unwrap();
        std::fs::create_dir(shm.join("knee_pfx_dir")).unwrap();
        let fifo = std::ffi::CString::new(shm.join("knee_pfx_fifo").to_str().unwrap()).unwrap();
        // SAFETY: mkfifo reads the NUL-terminated path the CString holds for the call.
        assert_eq!(unsafe { libc::mkfifo(fifo.as_ptr(), 0o600) }, 0);
        // A tree deeper than iceoryx2 ever nests, and a wide one.
        let mut deep = shm.join("deep");
        for i in 0..64 {
            deep = deep.join(format!("d{i}"));
        }
        std::fs::create_dir_all(&deep).unwrap();
        std::fs::write(deep.join("knee_pfx_deep"), b"").unwrap();
        let nested = shm.join("services");
        std::fs::create_dir(&nested).unwrap();
        std::fs::write(nested.join("knee_pfx_svc.service"), b"").unwrap();
        for i in 0..2000 {
            std::fs::write(shm.join(format!("noise{i}")), b"").unwrap();
        }
        let roots: [&Path; 2] = [&shm, &root.join("absent")];
        let mut found = run_files_in(&roots, "pfx").unwrap();
        found.sort();
        assert_eq!(found, vec![ours.clone(), nested.join("knee_pfx_svc.service")]);
        assert_eq!(run_prefixes_in(&roots).into_iter().collect::<Vec<_>>(), vec!["pfx".to_string(), "pfxx".to_string()]);
        // A root that is itself a link is not entered.
        let linked_root = root.join("linked");
        symlink(&shm, &linked_root).unwrap();
        assert!(run_files_in(&[&linked_root], "pfx").unwrap().is_empty());
        assert_eq!(remove_files(&found).unwrap(), 2);
        assert!(victim.exists() && !ours.exists());
        // Swapped for a link between the walk and the removal: left alone.
        std::fs::write(&ours, b"ours").unwrap();
        let listed = run_files_in(&roots, "pfx").unwrap();
        std::fs::remove_file(&ours).unwrap();
        symlink(&victim, &ours).unwrap();
        assert_eq!(listed, vec![ours.clone()]);
        assert_eq!(remove_files(&listed).unwrap(), 0, "the link put in its place is left alone");
        assert!(victim.exists());
        std::fs::remove_dir_all(&root).unwrap();
    }
}
