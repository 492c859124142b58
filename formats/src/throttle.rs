//! How often a stream of the same problem is logged.

/// Whether the `n`-th input refused for one reason is worth a log line:
/// the first ten, then the 100th, 1000th, 10000th... (each with the count so
/// far), so that a stream of noise costs a handful of lines, not one per
/// bad line; the counters in the report hold every one.
pub fn worth_logging(n: u64) -> bool {
    if n <= 10 {
        return true;
    }
    let mut p: u64 = 100;
    while p < n {
        p = p.saturating_mul(10);
    }
    p == n
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stream_of_refusals_is_logged_a_handful_of_times() {
        let logged: Vec<u64> = (1..=100_000).filter(|n| worth_logging(*n)).collect();
        assert_eq!(logged, [1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 100, 1000, 10_000, 100_000]);
        assert!(!worth_logging(u64::MAX - 1));
    }
}
