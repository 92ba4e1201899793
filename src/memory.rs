//! Process-wide memory settings for the binaries that run simulations (the CLI, and the
//! throughput benchmark, which includes this file): an allocator policy belongs to the process,
//! not to the engine.

/// Blocks at least this large are mapped on their own and unmapped when freed.
const MMAP_THRESHOLD_BYTES: i32 = 1 << 20;

/// Makes the system allocator give large blocks back to the system as soon as they are freed,
/// for a process that runs simulations: glibc's allocator otherwise raises its mmap threshold
/// to the size of each large block freed, and serves the next ones from a heap that does not
/// shrink, so that the peak resident set of a run holds the neighbor-list rebuilds' freed
/// arrays beside the live ones (a fifth more at 160,000 spheres: 1,056 B per sphere against 853). Fixing the threshold at
/// 1 MiB keeps the peak at what is live. Call it first in `main`; it does nothing off glibc.
pub fn return_large_blocks_to_the_system() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        extern "C" {
            fn mallopt(param: i32, value: i32) -> i32;
        }
        const M_MMAP_THRESHOLD: i32 = -3;
        // SAFETY: mallopt with a documented parameter; it only changes the allocator's policy.
        unsafe {
            mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES);
        }
    }
}
