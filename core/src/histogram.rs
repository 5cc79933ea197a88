//! A fixed-size latency histogram: constant memory however long a node runs, quantiles within
//! 1% of the exact value. Values below 128 are kept exactly; above, each power of two is split
//! into 64 buckets.

use serde::Serialize;

const EXACT: u64 = 128;
const SUB_BITS: u32 = 6;
const SUB: usize = 1 << SUB_BITS;
/// Buckets for values up to 2^63: the exact ones, then 64 per power of two from 2^7.
const BUCKETS: usize = EXACT as usize + (64 - 7) * SUB;

/// Counts of values (microseconds, say) in logarithmic buckets.
#[derive(Clone)]
pub struct Histogram {
    counts: Vec<u64>,
    total: u64,
    max: u64,
}

/// Quantiles of a histogram.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct Quantiles {
    /// Values recorded.
    pub samples: u64,
    /// Median.
    pub p50: u64,
    /// 99th percentile.
    pub p99: u64,
    /// Largest value recorded (exact).
    pub max: u64,
}

impl Default for Histogram {
    fn default() -> Self {
        Self { counts: vec![0; BUCKETS], total: 0, max: 0 }
    }
}

fn bucket(value: u64) -> usize {
    if value < EXACT {
        return value as usize;
    }
    let exponent = 63 - value.leading_zeros(); // >= 7
    let sub = (value >> (exponent - SUB_BITS)) as usize & (SUB - 1);
    EXACT as usize + (exponent as usize - 7) * SUB + sub
}

/// The midpoint of a bucket's range.
fn representative(index: usize) -> u64 {
    if index < EXACT as usize {
        return index as u64;
    }
    let exponent = (index - EXACT as usize) / SUB + 7;
    let sub = ((index - EXACT as usize) % SUB) as u64;
    let width = 1u64 << (exponent - SUB_BITS as usize);
    (1u64 << exponent) + sub * width + width / 2
}

impl Histogram {
    /// Records one value.
    pub fn record(&mut self, value: u64) {
        self.counts[bucket(value)] += 1;
        self.total += 1;
        self.max = self.max.max(value);
    }

    /// The value below which a fraction `q` of the recorded values lie (0 when empty).
    pub fn quantile(&self, q: f64) -> u64 {
        if self.total == 0 {
            return 0;
        }
        let rank = ((self.total - 1) as f64 * q.clamp(0.0, 1.0)).round() as u64;
        if rank == self.total - 1 {
            return self.max;
        }
        let mut seen = 0;
        for (index, &count) in self.counts.iter().enumerate() {
            seen += count;
            if seen > rank {
                return representative(index).min(self.max);
            }
        }
        self.max
    }

    /// Median, p99 and max.
    pub fn quantiles(&self) -> Quantiles {
        Quantiles {
            samples: self.total,
            p50: self.quantile(0.5),
            p99: self.quantile(0.99),
            max: self.max,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_are_within_one_percent_of_the_exact_ones() {
        let mut h = Histogram::default();
        // A skewed sample: many fast values and a long tail, as round trips have.
        let mut values: Vec<u64> = (0..20_000u64).map(|i| 40 + (i * i) % 5_000 + i / 7).collect();
        values.push(1_000_000);
        for &v in &values {
            h.record(v);
        }
        values.sort_unstable();
        for q in [0.0, 0.25, 0.5, 0.9, 0.99, 1.0] {
            let exact = values[((values.len() - 1) as f64 * q).round() as usize];
            let got = h.quantile(q);
            let error = (got as f64 - exact as f64).abs() / exact as f64;
            assert!(error <= 0.01, "q {q}: {got} against exact {exact}");
        }
        assert_eq!(h.quantiles().max, 1_000_000);
        assert_eq!(h.quantiles().samples, values.len() as u64);
    }

    #[test]
    fn small_values_are_exact_and_empty_is_zero() {
        let mut h = Histogram::default();
        assert_eq!(h.quantiles(), Quantiles { samples: 0, p50: 0, p99: 0, max: 0 });
        for v in [3, 3, 3, 5, 100] {
            h.record(v);
        }
        assert_eq!(h.quantile(0.5), 3);
        assert_eq!(h.quantile(1.0), 100);
        h.record(u64::MAX);
        assert_eq!(h.quantile(1.0), u64::MAX);
    }
}
