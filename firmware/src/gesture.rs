//! Press, long-press and double-press from the debounced edges of one button.

use crate::protocol::EventKind;
use crate::time::{Millis, elapsed};

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GestureTiming {
    /// Held this long: `LongPress`, while still held.
    pub long_press_ms: u32,
    /// A second press starting within this time after a release: `DoublePress`. A lone press is reported this
    /// long after its release, once it is clear no second press follows (0 reports it at the release).
    pub double_press_ms: u32,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Phase {
    Idle,
    /// Held since `since`; `spent` once this hold has produced its event (a long press, or the second press of a
    /// double), so neither its release nor a longer hold gives another.
    Down {
        since: Millis,
        spent: bool,
    },
    /// Released at `at` after a short press: a `Press` unless a second press comes in time.
    Released {
        at: Millis,
    },
}

/// Gesture recognition for one button. A press then a hold within the double-press window is a `DoublePress`
/// (at the second press); a hold past the long-press time is a `LongPress` and nothing else.
#[derive(Clone, Copy, Debug)]
pub struct Gestures {
    timing: GestureTiming,
    phase: Phase,
}

impl Gestures {
    pub const fn new(timing: GestureTiming) -> Self {
        Gestures { timing, phase: Phase::Idle }
    }

    /// A debounced edge: `pressed` is the new level.
    pub fn on_edge(&mut self, pressed: bool, now: Millis) -> Option<EventKind> {
        match (self.phase, pressed) {
            (Phase::Idle, true) => {
                self.phase = Phase::Down { since: now, spent: false };
                None
            }
            (Phase::Released { .. }, true) => {
                self.phase = Phase::Down { since: now, spent: true };
                Some(EventKind::DoublePress)
            }
            (Phase::Down { spent: true, .. }, false) => {
                self.phase = Phase::Idle;
                None
            }
            (Phase::Down { spent: false, .. }, false) => {
                self.phase = Phase::Released { at: now };
                self.tick(now)
            }
            // A repeated level (cannot come from a debouncer): nothing changes.
            _ => None,
        }
    }

    /// The passing of time, called every sample after `on_edge`.
    pub fn tick(&mut self, now: Millis) -> Option<EventKind> {
        match self.phase {
            Phase::Down { since, spent: false } if elapsed(now, since) >= self.timing.long_press_ms => {
                self.phase = Phase::Down { since, spent: true };
                Some(EventKind::LongPress)
            }
            Phase::Released { at } if elapsed(now, at) >= self.timing.double_press_ms => {
                self.phase = Phase::Idle;
                Some(EventKind::Press)
            }
            _ => None,
        }
    }
}
