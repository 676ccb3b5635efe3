//! The system's memory page size, for the code that hands page-aligned ranges to `madvise`
//! (the capture file mapping, the scan images).

/// The page size in bytes, a power of two; `None` where the system does not say.
pub fn size() -> Option<usize> {
    // SAFETY: sysconf reads a constant of the system.
    let page = unsafe { libc::sysconf(libc::_SC_PAGESIZE) };
    usize::try_from(page).ok().filter(|p| p.is_power_of_two())
}

#[cfg(test)]
mod tests {
    #[test]
    fn page_size_is_a_power_of_two_of_at_least_4_kib() {
        let p = super::size().expect("Linux reports its page size");
        assert!(p.is_power_of_two() && p >= 4096, "{p}");
    }
}
