//! `builtin_interfaces/Time` and nanoseconds since the epoch: the one place the
//! conversion is written (every node keys frames by a stamp's nanoseconds).

use crate::builtin_interfaces::msg::Time;

/// Nanoseconds in a second.
pub const NANOS_PER_SEC: i64 = 1_000_000_000;

/// Nanoseconds since the epoch of a stamp.
pub fn nanos_from_time(t: &Time) -> i64 {
    i64::from(t.sec) * NANOS_PER_SEC + i64::from(t.nanosec)
}

/// The stamp of `nanos` since the epoch (seconds saturate at the range of `i32`).
pub fn time_from_nanos(nanos: i64) -> Time {
    Time {
        sec: nanos
            .div_euclid(NANOS_PER_SEC)
            .clamp(i64::from(i32::MIN), i64::from(i32::MAX)) as i32,
        nanosec: nanos.rem_euclid(NANOS_PER_SEC) as u32,
    }
}

/// `t` plus `secs` seconds, rounded to the nanosecond.
pub fn add_secs(t: &Time, secs: f64) -> Time {
    time_from_nanos(nanos_from_time(t) + (secs * 1e9).round() as i64)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stamps_and_nanoseconds_round_trip() {
        let t = Time {
            sec: 1_600_000_000,
            nanosec: 500_000_000,
        };
        assert_eq!(nanos_from_time(&t), 1_600_000_000_500_000_000);
        assert_eq!(time_from_nanos(1_600_000_000_500_000_000), t);
        // negative times keep nanosec in 0..1e9
        assert_eq!(
            time_from_nanos(-1),
            Time {
                sec: -1,
                nanosec: 999_999_999
            }
        );
        assert_eq!(time_from_nanos(i64::MAX).sec, i32::MAX);
        let later = add_secs(&t, 0.75);
        assert_eq!((later.sec, later.nanosec), (1_600_000_001, 250_000_000));
    }
}
