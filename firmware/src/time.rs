//! Milliseconds on a free-running u32 clock (the RP2040 timer's low word wraps after 49.7 days): every duration is
//! a wrapping difference, so a wrap in the middle of a press or a countdown changes nothing.

/// A reading of the controller's millisecond clock.
pub type Millis = u32;

/// Milliseconds from `since` to `now`, correct across one wrap of the clock.
pub fn elapsed(now: Millis, since: Millis) -> u32 {
    now.wrapping_sub(since)
}
