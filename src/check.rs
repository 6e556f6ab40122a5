//! Range-checking helpers for configuration sections (ground layer: imports nothing of the
//! crate). Every message names `section.key`, the value and what was expected.

/// Range checks of one config section; every message names `section.key`, the value and what
/// was expected (`sac.gamma = 1.5, expected a value in [0, 1)`).
pub struct Check<'a>(pub &'a str);

impl Check<'_> {
    pub fn fail(&self, key: &str, value: String, want: &str) -> Result<(), String> {
        Err(format!("{}.{key} = {value}, expected {want}", self.0))
    }
    pub fn at_least_one(&self, key: &str, v: usize) -> Result<(), String> {
        if v == 0 {
            return self.fail(key, "0".into(), "at least 1");
        }
        Ok(())
    }
    pub fn positive(&self, key: &str, v: f64) -> Result<(), String> {
        if !(v.is_finite() && v > 0.0) {
            return self.fail(key, v.to_string(), "a finite value > 0");
        }
        Ok(())
    }
    pub fn non_negative(&self, key: &str, v: f64) -> Result<(), String> {
        if !(v.is_finite() && v >= 0.0) {
            return self.fail(key, v.to_string(), "a finite value >= 0");
        }
        Ok(())
    }
    /// `v` in `[0, 1)` (`closed = false`) or `[0, 1]` (`closed = true`).
    pub fn unit(&self, key: &str, v: f64, closed: bool) -> Result<(), String> {
        let ok = v >= 0.0 && if closed { v <= 1.0 } else { v < 1.0 };
        if !ok {
            let want = if closed { "[0, 1]" } else { "[0, 1)" };
            return self.fail(key, v.to_string(), &format!("a value in {want}"));
        }
        Ok(())
    }
    /// Hidden layer widths: at least one layer, none empty.
    pub fn widths(&self, key: &str, hidden: &[usize]) -> Result<(), String> {
        if hidden.is_empty() || hidden.contains(&0) {
            return self.fail(key, format!("{hidden:?}"), "non-empty, widths > 0");
        }
        Ok(())
    }
    /// A Polyak step in (0, 1].
    pub fn polyak(&self, key: &str, v: f64) -> Result<(), String> {
        if !(v.is_finite() && v > 0.0 && v <= 1.0) {
            return self.fail(key, v.to_string(), "a value in (0, 1]");
        }
        Ok(())
    }
}
