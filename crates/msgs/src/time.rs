//! Conversions of `builtin_interfaces` Time and Duration to and from nanoseconds.

use crate::builtin_interfaces::{Duration, Time};

const NS_PER_S: i64 = 1_000_000_000;

fn split_ns(ns: i64) -> (i32, u32) {
    let sec = ns.div_euclid(NS_PER_S);
    let nanosec = ns.rem_euclid(NS_PER_S) as u32;
    if sec > i32::MAX as i64 {
        (i32::MAX, 999_999_999)
    } else if sec < i32::MIN as i64 {
        (i32::MIN, 0)
    } else {
        (sec as i32, nanosec)
    }
}

impl Time {
    /// Time from nanoseconds since the epoch of its clock (saturates outside the int32 seconds range).
    pub fn from_nanos(stamp_ns: i64) -> Self {
        let (sec, nanosec) = split_ns(stamp_ns);
        Self { sec, nanosec }
    }

    /// Nanoseconds since the epoch of its clock.
    pub fn to_nanos(&self) -> i64 {
        self.sec as i64 * NS_PER_S + self.nanosec as i64
    }

    /// Seconds since the epoch of its clock, as a float.
    pub fn to_secs_f64(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
}

impl Duration {
    /// Duration from nanoseconds (saturates outside the int32 seconds range).
    pub fn from_nanos(duration_ns: i64) -> Self {
        let (sec, nanosec) = split_ns(duration_ns);
        Self { sec, nanosec }
    }

    /// Length in nanoseconds.
    pub fn to_nanos(&self) -> i64 {
        self.sec as i64 * NS_PER_S + self.nanosec as i64
    }

    /// Length in seconds, as a float.
    pub fn to_secs_f64(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
}

#[cfg(feature = "ros2")]
impl From<ros2_client::builtin_interfaces::Time> for Time {
    /// Converts ros2-client's Time (same wire layout) to this crate's.
    fn from(t: ros2_client::builtin_interfaces::Time) -> Self {
        Self::from_nanos(t.to_nanos())
    }
}

#[cfg(feature = "ros2")]
impl From<Time> for ros2_client::builtin_interfaces::Time {
    /// Converts this crate's Time to ros2-client's.
    fn from(t: Time) -> Self {
        Self::new(t.sec, t.nanosec)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nanos_round_trip_including_negative() {
        for ns in [
            0_i64,
            1,
            999_999_999,
            1_000_000_000,
            1_700_000_000_123_456_789,
            -1,
            -1_700_000_000,
        ] {
            assert_eq!(Time::from_nanos(ns).to_nanos(), ns);
            assert_eq!(Duration::from_nanos(ns).to_nanos(), ns);
        }
        // -1.7 s is {sec: -2, nanosec: 3e8} (builtin_interfaces/Time documentation).
        assert_eq!(
            Time::from_nanos(-1_700_000_000),
            Time {
                sec: -2,
                nanosec: 300_000_000
            }
        );
    }

    #[test]
    fn out_of_range_saturates() {
        assert_eq!(Time::from_nanos(i64::MAX).sec, i32::MAX);
        assert_eq!(Time::from_nanos(i64::MIN).sec, i32::MIN);
    }
}
