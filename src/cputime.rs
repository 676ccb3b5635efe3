//! Thread CPU time, for benchmarks and profiling tools.

/// CPU seconds this thread has used: benchmarks on a shared box time with it, because wall
/// time also counts the neighbours.
pub fn thread_cpu_s() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid timespec pointer for the duration of the call.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

#[cfg(test)]
mod tests {
    #[test]
    fn counts_this_threads_work_not_its_sleep() {
        let t0 = super::thread_cpu_s();
        std::thread::sleep(std::time::Duration::from_millis(50));
        let slept = super::thread_cpu_s() - t0;
        let t1 = super::thread_cpu_s();
        let mut x = 0u64;
        while super::thread_cpu_s() - t1 < 0.02 {
            x = x.wrapping_add(std::hint::black_box(1));
        }
        assert!(x > 0);
        assert!(slept < 0.02, "sleeping used {slept} s of CPU");
    }
}
