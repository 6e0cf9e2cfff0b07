//! Debouncing of one button contact sampled at a fixed rate (every millisecond on the board).

use crate::time::{Millis, elapsed};

/// A level counts only once the raw contact has shown it for `window_ms` without a change (the edge comes
/// `window_ms` after the change): every bounce restarts the wait, so a burst of bounces of any total length gives
/// one edge, `window_ms` after the last bounce. A glitch that lasts longer than `window_ms` is indistinguishable
/// from a real press and passes; the window is chosen above the switch's longest bounce for that reason (20 ms by
/// default; arcade buttons bounce for about 5).
#[derive(Clone, Copy, Debug)]
pub struct Debouncer {
    window_ms: u32,
    stable: bool,
    candidate: bool,
    candidate_since: Millis,
}

impl Debouncer {
    /// Starts released.
    pub const fn new(window_ms: u32, now: Millis) -> Self {
        Debouncer { window_ms, stable: false, candidate: false, candidate_since: now }
    }

    /// Feeds one raw sample (`true` = contact closed); returns the new debounced level when it changes.
    pub fn update(&mut self, raw: bool, now: Millis) -> Option<bool> {
        if raw != self.candidate {
            self.candidate = raw;
            self.candidate_since = now;
        }
        if self.candidate != self.stable && elapsed(now, self.candidate_since) >= self.window_ms {
            self.stable = self.candidate;
            return Some(self.stable);
        }
        None
    }

    /// The debounced level.
    pub fn is_pressed(&self) -> bool {
        self.stable
    }
}
