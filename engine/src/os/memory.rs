//! What memory this process has held.

/// The most resident memory this process has held at once, MB (the kernel's high-water mark).
pub fn peak_rss_mb() -> f64 {
    // SAFETY: rusage is plain integers, for which all zeroes is a value; getrusage writes
    // into the one we own.
    let mut usage: libc::rusage = unsafe { std::mem::zeroed() };
    unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut usage) };
    usage.ru_maxrss as f64 / 1024.0
}

#[cfg(test)]
mod tests {
    /// 64 MB touched raise the high-water mark by about as much (it is the process's, so
    /// other tests' memory may raise it more, never less).
    #[test]
    fn touching_memory_raises_the_peak() {
        let before = super::peak_rss_mb();
        let block = vec![1u8; 64 << 20];
        std::hint::black_box(&block);
        assert!(super::peak_rss_mb() >= before.max(64.0), "peak {} MB before {before}", super::peak_rss_mb());
    }
}
