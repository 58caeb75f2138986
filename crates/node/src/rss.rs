//! Resident memory and CPU time of this or another process (Linux `/proc/PID/status` `VmRSS`,
//! `/proc/PID/stat` utime + stime).

/// Resident set size of this process (kB), or `None` when `/proc` is not available.
pub fn rss_kb() -> Option<u64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    parse_vm_rss_kb(&status)
}

/// Resident set size of process `pid` (kB), or `None` when it is gone or `/proc` is missing.
pub fn process_rss_kb(pid: u32) -> Option<u64> {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    parse_vm_rss_kb(&status)
}

/// CPU time (user + system) of process `pid` so far, in clock ticks (see [`clock_ticks_per_s`]).
pub fn process_cpu_ticks(pid: u32) -> Option<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    parse_stat_cpu_ticks(&stat)
}

/// utime + stime (clock ticks) from the text of a `/proc/<pid>/stat` file (fields 14 and 15,
/// counted after the parenthesised command name, which may contain spaces).
pub fn parse_stat_cpu_ticks(stat: &str) -> Option<u64> {
    let rest = &stat[stat.rfind(')')? + 1..];
    let fields: Vec<&str> = rest.split_whitespace().collect();
    // rest starts at field 3 (state): utime is field 14, stime field 15.
    let utime: u64 = fields.get(11)?.parse().ok()?;
    let stime: u64 = fields.get(12)?.parse().ok()?;
    Some(utime + stime)
}

/// Clock ticks per second of `/proc/PID/stat` times (`getconf CLK_TCK`; 100 when unknown).
pub fn clock_ticks_per_s() -> u64 {
    std::process::Command::new("getconf")
        .arg("CLK_TCK")
        .output()
        .ok()
        .and_then(|o| String::from_utf8_lossy(&o.stdout).trim().parse().ok())
        .filter(|t: &u64| *t > 0)
        .unwrap_or(100)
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
    fn parses_proc_stat_cpu_time() {
        let s = "4242 (slip map) S 1 4242 4242 0 -1 4194560 1000 0 0 0 731 269 0 0 20 0 9 0 \
                 100 2000000 3000 18446744073709551615";
        assert_eq!(parse_stat_cpu_ticks(s), Some(1000));
        assert_eq!(parse_stat_cpu_ticks("4242 (x) S 1"), None);
        assert_eq!(parse_stat_cpu_ticks("garbage"), None);
    }

    #[test]
    fn reads_own_process_figures_on_linux() {
        if std::path::Path::new("/proc/self/stat").exists() {
            let pid = std::process::id();
            assert!(process_rss_kb(pid).unwrap() > 100);
            assert!(process_cpu_ticks(pid).is_some());
            assert!(clock_ticks_per_s() >= 1);
        }
    }

    #[test]
    fn reads_own_rss_on_linux() {
        if std::path::Path::new("/proc/self/status").exists() {
            let kb = rss_kb().unwrap();
            assert!(kb > 100, "rss {kb} kB");
        }
    }
}
