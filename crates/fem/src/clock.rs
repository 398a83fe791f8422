//! Process clocks for the performance records: CPU time and peak memory of this process.
//!
//! On the shared 2-core machine a step's wall time says little; its CPU time (user + system,
//! all threads) is the number the docs/performance*.md tables compare. Linux only (/proc/self);
//! elsewhere the CPU time is 0 and the peak memory NaN.

/// CPU time of this process (user + system, all threads) in seconds, from /proc/self/stat
/// (fields utime and stime, in clock ticks of 10 ms).
pub fn process_cpu_s() -> f64 {
    let Ok(s) = std::fs::read_to_string("/proc/self/stat") else {
        return 0.0;
    };
    // Fields after the parenthesised command name: state is field 3; utime 14, stime 15.
    let Some(rest) = s.rsplit_once(')').map(|r| r.1) else {
        return 0.0;
    };
    let f: Vec<&str> = rest.split_whitespace().collect();
    let tick = |i: usize| f.get(i).and_then(|x| x.parse::<f64>().ok()).unwrap_or(0.0);
    (tick(11) + tick(12)) / 100.0
}

/// Peak resident memory of this process so far (MB), VmHWM of /proc/self/status.
pub fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("VmHWM:"))
                .and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok())
        })
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A busy loop of ~0.2 s wall shows up as CPU time, and the peak memory is a plausible size.
    #[test]
    fn cpu_time_advances_with_work_and_peak_memory_is_read() {
        let c0 = process_cpu_s();
        let t0 = std::time::Instant::now();
        let mut x = 1.0f64;
        while t0.elapsed().as_secs_f64() < 0.2 {
            x = std::hint::black_box(x * 1.000_000_1 + 1e-9);
        }
        let dc = process_cpu_s() - c0;
        assert!(dc > 0.0 && dc < 5.0, "cpu {dc} s");
        let m = peak_rss_mb();
        assert!(m > 0.1 && m < 1e5, "peak {m} MB");
    }
}
