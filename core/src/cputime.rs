//! CPU time of a piece of work that runs on pools of its own.
//!
//! The engine runs every simulation on a rayon pool of its own, so the CPU time of the thread
//! that drives a rig run misses the work. Linux's task clock with `inherit`
//! (`perf_event_open(2)`) counts the thread that opens it and every thread it starts
//! afterwards, live or exited: opened before a run's pools start, it counts the whole run.

/// A task-clock counter of the calling thread and the threads it starts afterwards.
struct TaskClock {
    #[cfg(target_os = "linux")]
    fd: libc::c_int,
}

#[cfg(target_os = "linux")]
impl TaskClock {
    fn open() -> Option<Self> {
        // struct perf_event_attr, first version (PERF_ATTR_SIZE_VER0 = 64 bytes): type, size,
        // config, sample period, sample type, read format, then the flag bits.
        const PERF_TYPE_SOFTWARE: u32 = 1;
        const PERF_COUNT_SW_TASK_CLOCK: u64 = 1;
        const INHERIT: u64 = 1 << 1;
        const EXCLUDE_KERNEL: u64 = 1 << 5;
        const PERF_FLAG_FD_CLOEXEC: libc::c_ulong = 1 << 3;
        #[repr(C)]
        struct Attr {
            kind: u32,
            size: u32,
            config: u64,
            sample_period: u64,
            sample_type: u64,
            read_format: u64,
            flags: u64,
            wakeup_events: u32,
            bp_type: u32,
            config1: u64,
        }
        // Kernel time too where allowed (the CPU time proper); user time alone otherwise.
        for flags in [INHERIT, INHERIT | EXCLUDE_KERNEL] {
            let attr = Attr {
                kind: PERF_TYPE_SOFTWARE,
                size: std::mem::size_of::<Attr>() as u32,
                config: PERF_COUNT_SW_TASK_CLOCK,
                sample_period: 0,
                sample_type: 0,
                read_format: 0,
                flags,
                wakeup_events: 0,
                bp_type: 0,
                config1: 0,
            };
            // SAFETY: perf_event_open reads one perf_event_attr of the size it states; pid 0
            // and cpu -1 count the calling thread on any CPU.
            let fd = unsafe {
                libc::syscall(libc::SYS_perf_event_open, &attr as *const Attr, 0 as libc::pid_t, -1 as libc::c_int, -1 as libc::c_int, PERF_FLAG_FD_CLOEXEC)
            };
            if fd >= 0 {
                return Some(TaskClock { fd: fd as libc::c_int });
            }
        }
        None
    }

    fn read_s(&self) -> Option<f64> {
        let mut ns: u64 = 0;
        // SAFETY: a counter without read-format flags reads as one u64.
        let n = unsafe { libc::read(self.fd, &mut ns as *mut u64 as *mut libc::c_void, 8) };
        (n == 8).then(|| 1e-9 * ns as f64)
    }
}

#[cfg(target_os = "linux")]
impl Drop for TaskClock {
    fn drop(&mut self) {
        // SAFETY: the fd is this counter's own.
        unsafe { libc::close(self.fd) };
    }
}

#[cfg(not(target_os = "linux"))]
impl TaskClock {
    fn open() -> Option<Self> {
        None
    }
    fn read_s(&self) -> Option<f64> {
        None
    }
}

/// CPU seconds of the calling thread and of every thread it started since the first call on
/// this thread (one task-clock counter per thread, opened at that call); `None` where the
/// counter cannot be opened (no Linux, or `perf_event_paranoid` forbids it). Differences of two
/// readings on one thread are the CPU time of the work between them, pools included.
pub fn thread_and_pools_cpu_seconds() -> Option<f64> {
    thread_local! {
        static COUNTER: Option<TaskClock> = TaskClock::open();
    }
    COUNTER.with(|c| c.as_ref().and_then(TaskClock::read_s))
}

/// What [`run_cpu_seconds`] counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RunCpuMeasure {
    /// The calling thread and every thread it started since its first call (task clock).
    ThreadAndItsPools,
    /// The whole process (`getrusage(RUSAGE_SELF)`), where the task clock cannot be opened
    /// (no Linux, or `perf_event_paranoid` forbids it): right for a process that runs one
    /// simulation at a time.
    Process,
}

/// CPU seconds of the calling thread and of the pools it started since the first call on this
/// thread (a rig's simulations run on pools of their own); the process's CPU seconds where the
/// task clock cannot be opened. Call it once before a run starts its pools: the demcal CLI and
/// a campaign's case clock do.
pub fn run_cpu_seconds() -> (f64, RunCpuMeasure) {
    match thread_and_pools_cpu_seconds() {
        Some(s) => (s, RunCpuMeasure::ThreadAndItsPools),
        None => (process_cpu_seconds(), RunCpuMeasure::Process),
    }
}

/// User plus system CPU seconds of the whole process.
pub fn process_cpu_seconds() -> f64 {
    // SAFETY: getrusage writes one rusage through a valid pointer.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut u) } != 0 {
        return crate::rig::thread_cpu_seconds();
    }
    let tv = |t: libc::timeval| t.tv_sec as f64 + 1e-6 * t.tv_usec as f64;
    tv(u.ru_utime) + tv(u.ru_stime)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn burn(s: f64) {
        let t0 = crate::rig::thread_cpu_seconds();
        let mut x = 0u64;
        while crate::rig::thread_cpu_seconds() - t0 < s {
            for i in 0..10_000u64 {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(i);
            }
            std::hint::black_box(x);
        }
    }

    /// A stage that runs on a pool started after the first call counts the pool's work.
    #[test]
    fn the_run_clock_counts_the_pools_the_thread_starts() {
        let (a, _) = run_cpu_seconds();
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        pool.install(|| rayon::join(|| burn(0.03), || burn(0.03)));
        let (b, measure) = run_cpu_seconds();
        drop(pool);
        // Either measure sees the pool's 0.06 s (the process's counts the test harness's other
        // threads too, so only the lower bound holds).
        assert!(b - a >= 0.055, "{measure:?}: {} s of the pool's 0.06 s", b - a);
    }
}
