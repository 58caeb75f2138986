//! Resident memory of this process (Linux `/proc/self/status`, `VmRSS`).

/// Resident set size of this process (kB), or `None` when `/proc` is not available.
pub fn rss_kb() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    parse_vm_rss_kb(&status)
}

/// Extracts `VmRSS` (kB) from the text of a `/proc/<pid>/status` file.
pub fn parse_vm_rss_kb(status: &str) -> Option<u64> {
    status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|rest| rest.split_whitespace().next())
        .and_then(|n| n.parse().ok())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_proc_status() {
        let s = "Name:\tx\nVmPeak:\t  9 kB\nVmRSS:\t   12345 kB\nThreads: 3\n";
        assert_eq!(parse_vm_rss_kb(s), Some(12345));
        assert_eq!(parse_vm_rss_kb("Name: x\n"), None);
        assert_eq!(parse_vm_rss_kb("VmRSS: lots kB\n"), None);
    }

    #[test]
    fn reads_own_rss_on_linux() {
        if std::path::Path::new("/proc/self/status").exists() {
            let kb = rss_kb().unwrap();
            assert!(kb > 100, "rss {kb} kB");
        }
    }
}
