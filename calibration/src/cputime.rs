//! A case's own wall and CPU time.
//!
//! The CPU time counts the thread that runs the case and every thread it starts while it runs
//! (the engine's and the rig's own rayon pools are started inside a case): Linux's task clock
//! with `inherit` (`perf_event_open(2)`), read before the case's pools have exited, sums the
//! live and the exited ones. Where that counter cannot be opened (no Linux, or
//! `perf_event_paranoid` forbids it), only the CPU time of the running thread is counted
//! (`CLOCK_THREAD_CPUTIME_ID`), which misses work the case hands to pools of its own.

use serde::{Deserialize, Serialize};
use std::time::Instant;

/// What a case's `cpu_s` counts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CpuMeasure {
    /// The worker thread and every thread started during the case (task clock, inherited).
    CaseThreads,
    /// The worker thread alone.
    WorkerThread,
}

/// Times of one case.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CaseTimes {
    pub wall_s: f64,
    pub cpu_s: f64,
    pub cpu_measure: CpuMeasure,
}

/// Started on the thread that runs the case, before the case starts any thread.
pub struct CaseClock {
    wall: Instant,
    /// The thread's task clock at the start ([`demcal_core::cputime::thread_and_pools_cpu_seconds`],
    /// which the rig's stage clock reads too).
    counter_s: Option<f64>,
    thread_cpu_s: f64,
}

impl CaseClock {
    pub fn start() -> Self {
        CaseClock { counter_s: demcal_core::cputime::thread_and_pools_cpu_seconds(), thread_cpu_s: thread_cpu_s(), wall: Instant::now() }
    }

    /// Stops on the same thread as [`CaseClock::start`].
    pub fn stop(self) -> CaseTimes {
        let wall_s = self.wall.elapsed().as_secs_f64();
        match self.counter_s.zip(demcal_core::cputime::thread_and_pools_cpu_seconds()) {
            Some((a, b)) => CaseTimes { wall_s, cpu_s: b - a, cpu_measure: CpuMeasure::CaseThreads },
            None => CaseTimes { wall_s, cpu_s: thread_cpu_s() - self.thread_cpu_s, cpu_measure: CpuMeasure::WorkerThread },
        }
    }
}

/// CPU time of the calling thread (s).
pub fn thread_cpu_s() -> f64 {
    demcal_core::rig::thread_cpu_seconds()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Burns at least `s` seconds of CPU on the calling thread.
    fn burn(s: f64) {
        let t0 = thread_cpu_s();
        let mut x = 0u64;
        while thread_cpu_s() - t0 < s {
            for i in 0..10_000u64 {
                x = x.wrapping_mul(6364136223846793005).wrapping_add(i);
            }
            std::hint::black_box(x);
        }
    }

    #[test]
    fn the_case_clock_counts_the_threads_a_case_starts() {
        let clock = CaseClock::start();
        burn(0.02);
        // A pool of the case's own, as the engine starts one per simulation.
        let pool = rayon::ThreadPoolBuilder::new().num_threads(2).build().unwrap();
        pool.install(|| rayon::join(|| burn(0.03), || burn(0.03)));
        drop(pool);
        let t = clock.stop();
        assert!(t.wall_s > 0.0 && t.cpu_s >= 0.02, "{t:?}");
        match t.cpu_measure {
            CpuMeasure::CaseThreads => assert!(t.cpu_s >= 0.08, "the pool's 0.06 s are missing: {t:?}"),
            CpuMeasure::WorkerThread => assert!(t.cpu_s < 0.05, "{t:?}"),
        }
    }
}
