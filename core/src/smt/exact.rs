//! Exact rational values of `f32` numbers, for handing weights and states to Z3 without
//! rounding. Every finite `f32` or `f64` is `M * 2^E` with an integer `M`, so it is the fraction
//! `num / den` with `den` a power of two; both are produced as decimal strings (Z3's string
//! constructors are the ones that link against the system libz3 4.8.12).

/// A finite `f32` as an exact fraction of decimal integer strings, `(numerator, denominator)`,
/// in lowest terms (the denominator is positive). `None` for NaN and infinities.
pub fn f32_ratio(x: f32) -> Option<(String, String)> {
    // Every f32 is exactly an f64, so their fractions in lowest terms are the same.
    f64_ratio(f64::from(x))
}

/// A finite `f64` as an exact fraction of decimal integer strings, in lowest terms; `None` for
/// NaN and infinities.
pub fn f64_ratio(x: f64) -> Option<(String, String)> {
    if !x.is_finite() {
        return None;
    }
    let bits = x.to_bits();
    let negative = bits >> 63 == 1;
    let exponent = ((bits >> 52) & 0x7ff) as i32;
    let fraction = bits & ((1 << 52) - 1);
    let (mut mantissa, mut power) =
        if exponent == 0 { (fraction, -1074) } else { (fraction | 1 << 52, exponent - 1075) };
    if mantissa == 0 {
        return Some(("0".into(), "1".into()));
    }
    while power < 0 && mantissa % 2 == 0 {
        mantissa /= 2;
        power += 1;
    }
    let sign = if negative { "-" } else { "" };
    Some(if power >= 0 {
        (format!("{sign}{}", big_decimal(mantissa, power as u32)), "1".into())
    } else {
        (format!("{sign}{mantissa}"), big_decimal(1, (-power) as u32))
    })
}

/// `m * 2^k` in decimal, for any `k` an `f32` or `f64` can need.
fn big_decimal(m: u64, k: u32) -> String {
    const BASE: u64 = 1_000_000_000;
    // Little-endian base-10^9 digits.
    let mut digits = vec![m % BASE, m / BASE % BASE, m / BASE / BASE];
    for _ in 0..k {
        let mut carry = 0;
        for d in digits.iter_mut() {
            let v = *d * 2 + carry;
            *d = v % BASE;
            carry = v / BASE;
        }
        if carry > 0 {
            digits.push(carry);
        }
    }
    while digits.len() > 1 && digits.last() == Some(&0) {
        digits.pop();
    }
    let mut text = digits.last().map(u64::to_string).unwrap_or_default();
    for d in digits.iter().rev().skip(1) {
        text.push_str(&format!("{d:09}"));
    }
    text
}

#[cfg(test)]
mod tests {
    use super::*;

    fn approx(x: f32) -> f64 {
        let (n, d) = f32_ratio(x).unwrap();
        n.parse::<f64>().unwrap() / d.parse::<f64>().unwrap()
    }

    #[test]
    fn ratios_are_exact() {
        assert_eq!(f32_ratio(0.5), Some(("1".into(), "2".into())));
        assert_eq!(f32_ratio(-3.0), Some(("-3".into(), "1".into())));
        assert_eq!(f32_ratio(0.0), Some(("0".into(), "1".into())));
        assert_eq!(f32_ratio(0.1), Some(("13421773".into(), "134217728".into())));
        assert_eq!(f32_ratio(f32::NAN), None);
        assert_eq!(f32_ratio(f32::INFINITY), None);
        let (n, d) = f32_ratio(f32::MIN_POSITIVE / 4.0).unwrap();
        assert_eq!(n, "1");
        assert_eq!(d, "340282366920938463463374607431768211456", "2^128");
        assert_eq!(f64_ratio(0.1), Some(("3602879701896397".into(), "36028797018963968".into())));
        assert_eq!(f64_ratio(-2.5), Some(("-5".into(), "2".into())));
        for x in [1e30f32, -7.25e-20, 123456.78, f32::MAX] {
            assert!((approx(x) - f64::from(x)).abs() <= f64::from(x).abs() * 1e-15, "{x}");
        }
    }
}
