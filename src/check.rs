//! Range-checking helpers for configuration sections (ground layer: imports nothing of the
//! crate). Every message names `section.key`, the value and what was expected.

/// Most of any count (steps, iterations, epochs): far beyond any real run, small enough that
/// a typo (`1e20`) is refused instead of running for ever.
pub const MAX_COUNT: usize = 1_000_000_000;
/// Largest minibatch, and most transitions a replay buffer may hold.
pub const MAX_BATCH: usize = 1_000_000;
pub const MAX_BUFFER: usize = 100_000_000;
/// Widest hidden layer and most hidden layers of a network.
pub const MAX_WIDTH: usize = 4096;
pub const MAX_LAYERS: usize = 16;

/// Range checks of one config section; every message names `section.key`, the value and what
/// was expected (`sac.gamma = 1.5, expected a value in [0, 1)`).
pub struct Check<'a>(pub &'a str);

impl Check<'_> {
    pub fn fail(&self, key: &str, value: String, want: &str) -> Result<(), String> {
        Err(format!("{}.{key} = {value}, expected {want}", self.0))
    }
    /// A count in `1..=MAX_COUNT`.
    pub fn at_least_one(&self, key: &str, v: usize) -> Result<(), String> {
        self.count(key, v, MAX_COUNT)
    }
    /// A count in `1..=max` (sizes that are allocated: buffers, batches, grids).
    pub fn count(&self, key: &str, v: usize, max: usize) -> Result<(), String> {
        if !(1..=max).contains(&v) {
            return self.fail(key, v.to_string(), &format!("1 to {max}"));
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
    /// Hidden layer widths: 1 to [`MAX_LAYERS`] layers of 1 to [`MAX_WIDTH`] units.
    pub fn widths(&self, key: &str, hidden: &[usize]) -> Result<(), String> {
        let layers_ok = (1..=MAX_LAYERS).contains(&hidden.len());
        if !layers_ok || hidden.iter().any(|w| !(1..=MAX_WIDTH).contains(w)) {
            return self.fail(
                key,
                format!("{hidden:?}"),
                &format!("1 to {MAX_LAYERS} layers of 1 to {MAX_WIDTH} units"),
            );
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
