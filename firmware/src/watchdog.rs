//! The host watchdog: if the booth program stops sending output reports, the ring must not keep promising a photo.

use crate::time::{Millis, elapsed};

#[derive(Clone, Copy, Debug)]
pub struct HostWatchdog {
    timeout_ms: u32,
    last_heard: Millis,
    /// Latched, so a silence longer than the clock's wrap still reads as a silence.
    tripped: bool,
}

impl HostWatchdog {
    /// Armed from `now`: a host that never speaks trips it too.
    pub const fn new(timeout_ms: u32, now: Millis) -> Self {
        HostWatchdog { timeout_ms, last_heard: now, tripped: false }
    }

    /// A valid report from the host arrived.
    pub fn feed(&mut self, now: Millis) {
        self.last_heard = now;
        self.tripped = false;
    }

    /// Whether the host has been silent for the timeout or longer; call at least once per wrap of the clock.
    pub fn check(&mut self, now: Millis) -> bool {
        if !self.tripped && elapsed(now, self.last_heard) >= self.timeout_ms {
            self.tripped = true;
        }
        self.tripped
    }

    pub fn is_tripped(&self) -> bool {
        self.tripped
    }
}
