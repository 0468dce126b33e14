//! Command-line numbers, checked as the launch file's are: finite and in range, else clap's
//! usage error (exit code 2) naming the argument.

use hexmesh_config::MAX_DURATION_S;

fn number(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a number"))?;
    if !v.is_finite() {
        return Err(format!("`{s}` is not finite"));
    }
    Ok(v)
}

fn within(s: &str, lo: f64, lo_open: bool, hi: f64, unit: &str) -> Result<f64, String> {
    let v = number(s)?;
    let low_ok = if lo_open { v > lo } else { v >= lo };
    if !low_ok || v > hi {
        let open = if lo_open { "(" } else { "[" };
        return Err(format!("{v} is outside {open}{lo}, {hi}] {unit}"));
    }
    Ok(v)
}

/// A run length, s: (0, MAX_DURATION_S].
pub fn duration_s(s: &str) -> Result<f64, String> {
    within(s, 0.0, true, MAX_DURATION_S, "s")
}

/// A run length where 0 means until stopped, s: [0, MAX_DURATION_S].
pub fn duration_or_zero_s(s: &str) -> Result<f64, String> {
    within(s, 0.0, false, MAX_DURATION_S, "s")
}

/// A period or size where 0 means never/off: [0, 1e9].
pub fn zero_or_positive(s: &str) -> Result<f64, String> {
    within(s, 0.0, false, 1e9, "")
}

/// A rate, Hz: (0, 10000].
pub fn rate_hz(s: &str) -> Result<f64, String> {
    within(s, 0.0, true, 10_000.0, "Hz")
}

/// A slope range, deg: [0, 60].
pub fn range_deg(s: &str) -> Result<f64, String> {
    within(s, 0.0, false, 60.0, "deg")
}

/// A grid step, deg: (0, 60] (0 would be an endless grid).
pub fn step_deg(s: &str) -> Result<f64, String> {
    within(s, 0.0, true, 60.0, "deg")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_finite_huge_negative_and_zero_are_refused_where_meaningless() {
        for bad in ["inf", "-inf", "nan", "NaN", "1e300", "-1", "0", "x", ""] {
            assert!(duration_s(bad).is_err(), "{bad}");
        }
        assert_eq!(duration_s("2.5"), Ok(2.5));
        assert_eq!(duration_or_zero_s("0"), Ok(0.0));
        assert!(duration_or_zero_s("-0.1").is_err());
        assert!(rate_hz("0").is_err() && rate_hz("1e5").is_err());
        assert!(step_deg("0").is_err() && range_deg("0").is_ok());
        assert!(zero_or_positive("nan").is_err() && zero_or_positive("0") == Ok(0.0));
    }
}
