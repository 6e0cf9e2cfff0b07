//! The light ring: one frame of N RGB LEDs for a booth state at a time into that state. Integer arithmetic only
//! (no floating point unit on a Cortex-M0+, no libm in `core`), so the frames are exact and testable as goldens.

use crate::protocol::BoothState;

#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Rgb {
    pub r: u8,
    pub g: u8,
    pub b: u8,
}

impl Rgb {
    pub const OFF: Rgb = Rgb::new(0, 0, 0);

    pub const fn new(r: u8, g: u8, b: u8) -> Self {
        Rgb { r, g, b }
    }
}

pub const READY_COLOUR: Rgb = Rgb::new(40, 90, 255);
pub const COUNTDOWN_COLOUR: Rgb = Rgb::new(255, 140, 0);
pub const HOLD_STILL_COLOUR: Rgb = Rgb::new(255, 255, 255);
pub const WORKING_COLOUR: Rgb = Rgb::new(120, 0, 255);
pub const DONE_COLOUR: Rgb = Rgb::new(0, 255, 60);
pub const ERROR_COLOUR: Rgb = Rgb::new(255, 0, 0);

/// The ready pulse: a triangle wave of this period between `READY_FLOOR` and full level.
pub const READY_PERIOD_MS: u32 = 2000;
pub const READY_FLOOR: u32 = 32;
/// The error blink: on for half of this period, then off.
pub const ERROR_PERIOD_MS: u32 = 1000;

/// What the ring shows: a state, how long the ring has been in it, and the host's parameters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Scene {
    pub state: BoothState,
    pub elapsed_ms: u32,
    /// Percent, for `Working`.
    pub progress: u8,
    /// Seconds, for `Countdown`.
    pub countdown_s: u8,
    pub brightness: u8,
}

/// `colour` at `level`/255, then at `brightness`/255, rounded to nearest.
fn scale(colour: Rgb, level: u32, brightness: u8) -> Rgb {
    let f = |c: u8| ((u32::from(c) * level * u32::from(brightness) + 255 * 255 / 2) / (255 * 255)) as u8;
    Rgb::new(f(colour.r), f(colour.g), f(colour.b))
}

/// LEDs 0.. lit for `numerator/denominator` of the ring, the boundary LED at its fraction: the level of each LED,
/// 0..=255.
fn fill_level(led: usize, leds: usize, numerator: u64, denominator: u64) -> u32 {
    let units = numerator * leds as u64 * 255 / denominator;
    units.saturating_sub(led as u64 * 255).min(255) as u32
}

impl Scene {
    /// Writes the frame into `leds` (any ring size; LED 0 is where sweeps start).
    pub fn render(&self, leds: &mut [Rgb]) {
        let n = leds.len();
        let t = self.elapsed_ms;
        for (i, led) in leds.iter_mut().enumerate() {
            *led = match self.state {
                BoothState::Off => Rgb::OFF,
                BoothState::Ready => {
                    let phase = t % READY_PERIOD_MS;
                    let half = READY_PERIOD_MS / 2;
                    let tri = if phase < half { phase } else { READY_PERIOD_MS - phase };
                    scale(READY_COLOUR, READY_FLOOR + (255 - READY_FLOOR) * tri / half, self.brightness)
                }
                BoothState::Countdown => {
                    // The ring starts full and empties toward LED 0 as the seconds run out.
                    let total = u64::from(self.countdown_s) * 1000;
                    let remaining = total.saturating_sub(u64::from(t));
                    let level = if total == 0 { 0 } else { fill_level(i, n, remaining, total) };
                    scale(COUNTDOWN_COLOUR, level, self.brightness)
                }
                BoothState::HoldStill => scale(HOLD_STILL_COLOUR, 255, self.brightness),
                BoothState::Working => {
                    let level = fill_level(i, n, u64::from(self.progress.min(100)), 100);
                    scale(WORKING_COLOUR, level, self.brightness)
                }
                BoothState::Done => scale(DONE_COLOUR, 255, self.brightness),
                BoothState::Error => {
                    let on = t % ERROR_PERIOD_MS < ERROR_PERIOD_MS / 2;
                    if on { scale(ERROR_COLOUR, 255, self.brightness) } else { Rgb::OFF }
                }
            };
        }
    }

    /// The frame of a ring of `N` LEDs.
    pub fn frame<const N: usize>(&self) -> [Rgb; N] {
        let mut leds = [Rgb::OFF; N];
        self.render(&mut leds);
        leds
    }
}
