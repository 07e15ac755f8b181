//! Small helpers without a crate of their own: UTC timestamps and tty detection.
//!
//! ```
//! assert_eq!(runtime::util::utc_stamp(0), "19700101T000000Z");
//! assert_eq!(runtime::util::utc_stamp(1_700_000_000), "20231114T221320Z");
//! ```

/// `YYYYMMDDTHHMMSSZ` of a Unix time (proleptic Gregorian calendar).
pub fn utc_stamp(unix_s: u64) -> String {
    let (y, m, d, hh, mm, ss) = civil(unix_s);
    format!("{y:04}{m:02}{d:02}T{hh:02}{mm:02}{ss:02}Z")
}

/// ISO-8601 `YYYY-MM-DDTHH:MM:SSZ`.
pub fn utc_iso(unix_s: u64) -> String {
    let (y, m, d, hh, mm, ss) = civil(unix_s);
    format!("{y:04}-{m:02}-{d:02}T{hh:02}:{mm:02}:{ss:02}Z")
}

/// (year, month, day, hour, minute, second) of a Unix time.
fn civil(unix_s: u64) -> (i64, u32, u32, u64, u64, u64) {
    let (y, m, d) = civil_from_days((unix_s / 86_400) as i64);
    let s = unix_s % 86_400;
    (y, m, d, s / 3600, (s / 60) % 60, s % 60)
}

/// Now as Unix seconds.
pub fn unix_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0)
}

// Days since 1970-01-01 → (year, month, day); H. Hinnant's algorithm.
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

/// True when stdout is a terminal (the progress bar is drawn only then).
pub fn stdout_is_tty() -> bool {
    // SAFETY: isatty on a standard descriptor.
    unsafe { libc::isatty(libc::STDOUT_FILENO) == 1 }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn leap_days() {
        assert_eq!(utc_stamp(951_782_400), "20000229T000000Z");
        assert_eq!(utc_iso(4_107_456_000), "2100-02-28T00:00:00Z");
        assert_eq!(utc_iso(4_107_542_400), "2100-03-01T00:00:00Z");
    }
}
