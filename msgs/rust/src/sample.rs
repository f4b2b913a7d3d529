//! Deterministic sample values of every generated type, so tests can exercise each
//! field (empty and non-empty sequences, fixed arrays, strings, extreme integers)
//! without writing a fixture per type.

/// A message that can produce sample value number `k`.
pub trait Sample {
    /// The `k`-th sample; different `k` give different values and sequence lengths.
    fn sample(k: u32) -> Self;
}

/// A primitive that can produce a sample for field `index` of sample `k`.
pub trait SamplePrimitive {
    /// The value.
    fn sample(k: u32, index: usize) -> Self;
}

/// Length of a sequence field: 0, 1 or 2 elements, capped by a bound.
pub fn sequence_len(k: u32, index: usize, bound: usize) -> usize {
    ((k as usize + index) % 3).min(bound)
}

fn mix(k: u32, index: usize) -> u64 {
    u64::from(k)
        .wrapping_mul(31)
        .wrapping_add(index as u64 * 7 + 3)
}

macro_rules! unsigned {
    ($($t:ty),*) => {$(
        impl SamplePrimitive for $t {
            fn sample(k: u32, index: usize) -> Self {
                if k % 5 == 4 { <$t>::MAX } else { (mix(k, index) % 100) as $t }
            }
        }
    )*};
}
macro_rules! signed {
    ($($t:ty),*) => {$(
        impl SamplePrimitive for $t {
            fn sample(k: u32, index: usize) -> Self {
                match k % 5 {
                    4 => <$t>::MIN,
                    3 => <$t>::MAX,
                    _ => (mix(k, index) % 100) as $t - 50,
                }
            }
        }
    )*};
}
unsigned!(u8, u16, u32, u64);
signed!(i8, i16, i32, i64);

impl SamplePrimitive for bool {
    fn sample(k: u32, index: usize) -> Self {
        (k as usize + index) % 2 == 0
    }
}

impl SamplePrimitive for f32 {
    fn sample(k: u32, index: usize) -> Self {
        // quarters are exact in binary, so every encoder produces the same bytes
        (mix(k, index) % 64) as f32 * 0.25 - 4.0
    }
}

impl SamplePrimitive for f64 {
    fn sample(k: u32, index: usize) -> Self {
        if k % 5 == 4 {
            -1.0e300
        } else {
            (mix(k, index) % 512) as f64 * 0.125 - 16.0
        }
    }
}

impl SamplePrimitive for String {
    fn sample(k: u32, index: usize) -> Self {
        match (k as usize + index) % 3 {
            0 => String::new(),
            1 => format!("f{index}k{k}"),
            _ => format!("ünï→{index}"),
        }
    }
}
