//! The host clock of the latency stamps: `CLOCK_MONOTONIC`, which every
//! process on one machine shares, so a stamp taken in one service can be
//! subtracted from one taken in another.

/// Nanoseconds of the host's monotonic clock.
pub fn mono_nanos() -> u64 {
    nanos(rustix::time::ClockId::Monotonic)
}

/// Nanoseconds of CPU time the calling thread has run
/// (`CLOCK_THREAD_CPUTIME_ID`): a span of it is the work done, without the
/// time the thread waited for a CPU, which on a host whose stages outnumber
/// its cores is most of a slow span.
pub fn thread_cpu_nanos() -> u64 {
    nanos(rustix::time::ClockId::ThreadCPUTime)
}

/// `clock` in nanoseconds; both start at zero or later (boot, the
/// thread's start), so both fields are non-negative.
fn nanos(clock: rustix::time::ClockId) -> u64 {
    let t = rustix::time::clock_gettime(clock);
    (t.tv_sec as u64).saturating_mul(1_000_000_000).saturating_add(t.tv_nsec as u64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thread_cpu_time_counts_work_not_sleep() {
        let a = thread_cpu_nanos();
        std::thread::sleep(std::time::Duration::from_millis(50));
        let slept = thread_cpu_nanos() - a;
        let b = thread_cpu_nanos();
        let mut x = 0u64;
        while thread_cpu_nanos() - b < 20_000_000 {
            x = std::hint::black_box(x.wrapping_add(1));
        }
        assert!(slept < 20_000_000, "a 50 ms sleep ran {slept} ns");
        assert!(x > 0);
    }

    #[test]
    fn monotonic_and_in_nanoseconds() {
        let a = mono_nanos();
        std::thread::sleep(std::time::Duration::from_millis(5));
        let b = mono_nanos();
        assert!(b >= a + 5_000_000, "{a} -> {b}");
        assert!(b - a < 5_000_000_000);
    }
}
