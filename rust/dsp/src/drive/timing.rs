//! Real-time plumbing: the absolute-deadline ticker, the process's real-time setup, and HDR
//! histograms of the loop's timing.

use core::sync::atomic::{AtomicBool, AtomicI32, Ordering};
use hdrhistogram::Histogram;

static STOP_REQUESTED: AtomicBool = AtomicBool::new(false);
/// The first signal that asked for the stop (0 before one): the launcher tells a stop it
/// asked for from one it did not by the name the target's last line gives.
static STOP_SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(signum: libc::c_int) {
    let _ = STOP_SIGNAL.compare_exchange(0, signum, Ordering::SeqCst, Ordering::SeqCst);
    STOP_REQUESTED.store(true, Ordering::SeqCst);
}

/// Routes SIGINT and SIGTERM to a stop request, and asks the kernel to send SIGTERM when the
/// launching process dies, so an orphaned target always ends in the safe state.
pub fn install_stop_signals() {
    // SAFETY: sigaction with a zeroed struct whose handler is an extern "C" fn that only stores to an atomic (async-signal-safe).
    unsafe {
        let handler: extern "C" fn(libc::c_int) = on_signal;
        libc::signal(libc::SIGINT, handler as libc::sighandler_t);
        libc::signal(libc::SIGTERM, handler as libc::sighandler_t);
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
    }
}

pub fn stop_requested() -> bool {
    STOP_REQUESTED.load(Ordering::SeqCst)
}

/// The name of the signal that asked for the stop (SIGINT or SIGTERM), None if none did.
pub fn stop_signal() -> Option<&'static str> {
    match STOP_SIGNAL.load(Ordering::SeqCst) {
        libc::SIGINT => Some("SIGINT"),
        libc::SIGTERM => Some("SIGTERM"),
        _ => None,
    }
}

#[inline]
pub fn now_ns() -> i64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes only the timespec it is given, which lives on this stack.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec * 1_000_000_000 + ts.tv_nsec
}

#[inline]
pub fn sleep_until_ns(t: i64) {
    let ts = libc::timespec { tv_sec: (t / 1_000_000_000) as libc::time_t, tv_nsec: (t % 1_000_000_000) as libc::c_long };
    // SAFETY: clock_nanosleep reads the timespec on this stack and is given no remainder pointer.
    unsafe {
        while libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, core::ptr::null_mut()) == libc::EINTR {
            if stop_requested() {
                break;
            }
        }
    }
}

/// How the process asks for real-time service. Each request falls back with a warning when
/// the system refuses it (no privileges, no such CPU).
#[derive(Clone, Debug, Default)]
pub struct RealtimeSetup {
    /// SCHED_FIFO priority (1–99); None keeps the normal scheduler.
    pub fifo_priority: Option<i32>,
    /// Pin the thread to this CPU.
    pub cpu: Option<usize>,
    /// mlockall(MCL_CURRENT | MCL_FUTURE): no page faults in the loop.
    pub lock_memory: bool,
}

/// What was granted; `warnings` says what was refused and why.
#[derive(Clone, Debug, Default)]
pub struct RealtimeGranted {
    pub fifo_priority: Option<i32>,
    pub cpu: Option<usize>,
    pub memory_locked: bool,
    pub warnings: Vec<String>,
}

fn os_error() -> String {
    std::io::Error::last_os_error().to_string()
}

impl RealtimeGranted {
    /// `fifo_priority`, `cpu`, `memory_locked` and `warnings`.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({"fifo_priority": self.fifo_priority, "cpu": self.cpu, "memory_locked": self.memory_locked, "warnings": self.warnings})
    }
}

/// Applies `setup` to the calling thread.
pub fn apply_realtime(setup: &RealtimeSetup) -> RealtimeGranted {
    let mut g = RealtimeGranted::default();
    if setup.lock_memory {
        // SAFETY: mlockall takes flags only and touches no memory of ours.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } == 0 {
            g.memory_locked = true;
        } else {
            g.warnings.push(format!("mlockall refused ({}); page faults may stall the loop", os_error()));
        }
    }
    if let Some(cpu) = setup.cpu {
        // SAFETY: sysconf takes a constant and returns a number.
        let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
        if cpu as i64 >= n as i64 {
            g.warnings.push(format!("CPU {cpu} does not exist ({n} online); not pinned"));
        } else {
            // SAFETY: the cpu_set_t is a plain bit set, zeroed, filled by CPU_SET below the count sysconf gave, and read by sched_setaffinity for this thread.
            unsafe {
                let mut set: libc::cpu_set_t = core::mem::zeroed();
                libc::CPU_SET(cpu, &mut set);
                if libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set) == 0 {
                    g.cpu = Some(cpu);
                } else {
                    g.warnings.push(format!("pinning to CPU {cpu} refused ({})", os_error()));
                }
            }
        }
    }
    if let Some(prio) = setup.fifo_priority {
        let param = libc::sched_param { sched_priority: prio.clamp(1, 99) };
        // SAFETY: sched_setscheduler reads the sched_param on this stack; pid 0 is this thread.
        if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
            g.fifo_priority = Some(param.sched_priority);
        } else {
            g.warnings.push(format!("SCHED_FIFO {prio} refused ({}); running on the normal scheduler", os_error()));
        }
    }
    g
}

/// Returns the calling thread to the normal scheduler (after a benchmark block).
pub fn release_realtime() {
    let param = libc::sched_param { sched_priority: 0 };
    // SAFETY: sched_setscheduler reads the sched_param on this stack; pid 0 is this thread.
    unsafe { libc::sched_setscheduler(0, libc::SCHED_OTHER, &param) };
}

/// One wake-up of the ticker.
#[derive(Clone, Copy, Debug)]
pub struct Wake {
    /// The tick index (deadlines skipped by overruns included).
    pub tick: u64,
    pub woke_ns: i64,
    /// How late the wake-up came after the deadline.
    pub lateness_ns: i64,
    /// Time since the previous wake-up.
    pub period_ns: i64,
}

/// Absolute deadlines every `period_ns` on CLOCK_MONOTONIC: sleep to `spin_ns` before each,
/// then spin. When a tick's work runs past the next deadline, the missed deadlines are
/// skipped and counted — never caught up in a burst.
pub struct Ticker {
    period_ns: i64,
    spin_ns: i64,
    deadline: i64,
    last_wake: i64,
    tick: u64,
    pub overruns: u64,
}

impl Ticker {
    pub fn new(period_ns: i64, spin_ns: i64) -> Ticker {
        let start = now_ns() + period_ns;
        Ticker { period_ns, spin_ns, deadline: start, last_wake: start - period_ns, tick: 0, overruns: 0 }
    }

    /// Waits for the next deadline.
    #[inline]
    pub fn wait(&mut self) -> Wake {
        if self.deadline - self.spin_ns > now_ns() {
            sleep_until_ns(self.deadline - self.spin_ns);
        }
        let mut now = now_ns();
        while now < self.deadline {
            core::hint::spin_loop();
            now = now_ns();
        }
        let w = Wake { tick: self.tick, woke_ns: now, lateness_ns: now - self.deadline, period_ns: now - self.last_wake };
        self.last_wake = now;
        w
    }

    /// Ends the tick that woke at `woke_ns`; returns its compute time.
    #[inline]
    pub fn done(&mut self, woke_ns: i64) -> i64 {
        let end = now_ns();
        self.tick += 1;
        self.deadline += self.period_ns;
        if end > self.deadline {
            let missed = ((end - self.deadline) / self.period_ns + 1) as u64;
            self.overruns += missed;
            self.tick += missed;
            self.deadline += missed as i64 * self.period_ns;
        }
        end - woke_ns
    }
}

/// Percentiles of one histogram, µs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Distribution {
    pub count: u64,
    pub p50_us: f64,
    pub p99_us: f64,
    pub p999_us: f64,
    pub max_us: f64,
}

/// HDR histograms (1 ns to 10 s, 3 significant digits) of a loop's lateness, period and
/// compute. Recording never allocates.
pub struct LoopTiming {
    pub lateness: Histogram<u64>,
    pub period: Histogram<u64>,
    pub compute: Histogram<u64>,
}

impl Default for LoopTiming {
    fn default() -> Self {
        let h = || Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3).expect("valid histogram bounds");
        LoopTiming { lateness: h(), period: h(), compute: h() }
    }
}

fn distribution(h: &Histogram<u64>) -> Distribution {
    let us = |v: u64| v as f64 * 1e-3;
    Distribution {
        count: h.len(),
        p50_us: us(h.value_at_quantile(0.5)),
        p99_us: us(h.value_at_quantile(0.99)),
        p999_us: us(h.value_at_quantile(0.999)),
        max_us: us(h.max()),
    }
}

/// A histogram (ns) as the host reads it, µs: `count`, `p50`, `p99`, `p999`, `max`, and
/// `buckets`, the histogram itself for plots: (value µs, count) of every non-empty bucket.
pub fn histogram_json(h: &Histogram<u64>) -> serde_json::Value {
    let d = distribution(h);
    let buckets: Vec<(f64, u64)> = h.iter_recorded().map(|v| (v.value_iterated_to() as f64 * 1e-3, v.count_at_value())).collect();
    serde_json::json!({"buckets": buckets, "count": d.count, "p50": d.p50_us, "p99": d.p99_us, "p999": d.p999_us, "max": d.max_us})
}

impl LoopTiming {
    /// `lateness`, `period` and `compute`, each as [`histogram_json`].
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({"lateness": histogram_json(&self.lateness), "period": histogram_json(&self.period), "compute": histogram_json(&self.compute)})
    }

    #[inline]
    pub fn record_wake(&mut self, w: &Wake, first: bool) {
        self.lateness.saturating_record(w.lateness_ns.max(1) as u64);
        if !first {
            self.period.saturating_record(w.period_ns.max(1) as u64);
        }
    }

    #[inline]
    pub fn record_compute(&mut self, ns: i64) {
        self.compute.saturating_record(ns.max(1) as u64);
    }

    pub fn summary(&self) -> [(&'static str, Distribution); 3] {
        [("lateness", distribution(&self.lateness)), ("period", distribution(&self.period)), ("compute", distribution(&self.compute))]
    }
}
