//! The whole controller as the board runs it: sample the buttons every millisecond, hand the USB stack an input
//! report when one is due, give it the host's output reports, and draw the ring. No hardware in here, so the same
//! code runs in the host tests and in the appliance's simulated controller.

use crate::debounce::Debouncer;
use crate::gesture::{GestureTiming, Gestures};
use crate::protocol::{
    BoothState, ButtonEvent, DecodeError, EventList, FIRMWARE_VERSION, INPUT_REPORT_LEN, InputReport, MAX_BUTTONS,
    OutputReport,
};
use crate::ring::{Rgb, Scene};
use crate::time::{Millis, elapsed};
use crate::watchdog::HostWatchdog;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Config {
    pub debounce_ms: u32,
    pub gestures: GestureTiming,
    /// Host silence after which the ring falls back to `Error`.
    pub host_timeout_ms: u32,
    /// An input report at least this often, so the host sees the controller (and its version) even when idle.
    pub heartbeat_ms: u32,
    /// Brightness of the error fallback, which must be visible whatever the host last asked for.
    pub fallback_brightness: u8,
}

impl Default for Config {
    fn default() -> Self {
        Config {
            debounce_ms: 20,
            gestures: GestureTiming { long_press_ms: 1500, double_press_ms: 300 },
            host_timeout_ms: 3000,
            heartbeat_ms: 1000,
            fallback_brightness: 160,
        }
    }
}

/// Events waiting for an input report; the USB stack takes reports every few milliseconds, so this only fills
/// when the host stops reading, and then the newest events are the ones dropped.
const QUEUE: usize = 16;

#[derive(Clone, Copy, Debug)]
struct Button {
    debouncer: Debouncer,
    gestures: Gestures,
}

/// The controller with `B` buttons (at most [`MAX_BUTTONS`]).
#[derive(Clone, Debug)]
pub struct Controller<const B: usize> {
    config: Config,
    buttons: [Button; B],
    queue: [Option<ButtonEvent>; QUEUE],
    queued: usize,
    dropped: u32,
    sequence: u16,
    last_report: Option<(Millis, u8, bool)>,
    host: OutputReport,
    /// When the state now shown began (a host state change, or the watchdog tripping).
    shown_since: Millis,
    watchdog: HostWatchdog,
}

impl<const B: usize> Controller<B> {
    const FITS: () = assert!(B <= MAX_BUTTONS, "the button bitmask has 8 bits");

    /// Boots at `now`: ring off, every button released, the watchdog armed.
    pub fn new(config: Config, now: Millis) -> Self {
        let () = Self::FITS;
        let button =
            Button { debouncer: Debouncer::new(config.debounce_ms, now), gestures: Gestures::new(config.gestures) };
        Controller {
            config,
            buttons: [button; B],
            queue: [None; QUEUE],
            queued: 0,
            dropped: 0,
            sequence: 0,
            last_report: None,
            host: OutputReport { state: BoothState::Off, progress: 0, brightness: 0, countdown_s: 0 },
            shown_since: now,
            watchdog: HostWatchdog::new(config.host_timeout_ms, now),
        }
    }

    /// One sample of the raw contacts (bit i = button i closed), taken every millisecond.
    pub fn step(&mut self, now: Millis, raw: u8) {
        for index in 0..B {
            let button = &mut self.buttons[index];
            let mut found: [Option<_>; 2] = [None, None];
            if let Some(level) = button.debouncer.update(raw & (1 << index) != 0, now) {
                found[0] = button.gestures.on_edge(level, now);
            }
            found[1] = button.gestures.tick(now);
            for kind in found.into_iter().flatten() {
                self.enqueue(ButtonEvent { kind, button: index as u8 });
            }
        }
        let was_tripped = self.watchdog.is_tripped();
        if self.watchdog.check(now) && !was_tripped {
            self.shown_since = now;
        }
    }

    fn enqueue(&mut self, event: ButtonEvent) {
        if self.queued == QUEUE {
            self.dropped = self.dropped.saturating_add(1);
        } else {
            self.queue[self.queued] = Some(event);
            self.queued += 1;
        }
    }

    /// An output report from the host. A valid one feeds the watchdog; a refused one changes nothing (so a host of
    /// another protocol version ends in the error fallback rather than in a misread ring).
    pub fn on_output_report(&mut self, bytes: &[u8], now: Millis) -> Result<(), DecodeError> {
        let report = OutputReport::decode(bytes)?;
        let was_tripped = self.watchdog.is_tripped();
        self.watchdog.feed(now);
        // Re-sent states keep their animation running; a new state, a new countdown or a recovery restarts it.
        let restart = was_tripped
            || report.state != self.host.state
            || (report.state == BoothState::Countdown && report.countdown_s != self.host.countdown_s);
        if restart {
            self.shown_since = now;
        }
        self.host = report;
        Ok(())
    }

    /// The next input report, if one is due: events are waiting, a button level or the watchdog flag changed, or
    /// the heartbeat is due. Call whenever the USB IN endpoint is free.
    pub fn poll_input_report(&mut self, now: Millis) -> Option<[u8; INPUT_REPORT_LEN]> {
        let buttons = self.buttons_held();
        let lost = self.watchdog.is_tripped();
        let due = match self.last_report {
            None => true,
            Some((at, last_buttons, last_lost)) => {
                self.queued > 0
                    || buttons != last_buttons
                    || lost != last_lost
                    || elapsed(now, at) >= self.config.heartbeat_ms
            }
        };
        if !due {
            return None;
        }
        let mut events = EventList::default();
        let take = self.queued.min(crate::protocol::MAX_EVENTS_PER_REPORT);
        for event in self.queue[..take].iter().flatten() {
            events.push(*event);
        }
        self.queue.copy_within(take.., 0);
        self.queued -= take;
        let report =
            InputReport { firmware: FIRMWARE_VERSION, sequence: self.sequence, buttons, host_lost: lost, events };
        self.sequence = self.sequence.wrapping_add(1);
        self.last_report = Some((now, buttons, lost));
        Some(report.encode())
    }

    /// Debounced levels, bit i = button i held.
    pub fn buttons_held(&self) -> u8 {
        self.buttons.iter().enumerate().fold(0, |bits, (i, b)| bits | (u8::from(b.debouncer.is_pressed()) << i))
    }

    pub fn host_lost(&self) -> bool {
        self.watchdog.is_tripped()
    }

    /// Events that did not fit the queue because the host stopped reading.
    pub fn dropped_events(&self) -> u32 {
        self.dropped
    }

    /// What the ring shows at `now`: the host's state, or the error fallback while the host is silent.
    pub fn scene(&self, now: Millis) -> Scene {
        let elapsed_ms = elapsed(now, self.shown_since);
        if self.watchdog.is_tripped() {
            Scene {
                state: BoothState::Error,
                elapsed_ms,
                progress: 0,
                countdown_s: 0,
                brightness: self.config.fallback_brightness,
            }
        } else {
            Scene {
                state: self.host.state,
                elapsed_ms,
                progress: self.host.progress,
                countdown_s: self.host.countdown_s,
                brightness: self.host.brightness,
            }
        }
    }

    /// Draws the ring at `now`.
    pub fn render(&self, now: Millis, leds: &mut [Rgb]) {
        self.scene(now).render(leds);
    }
}
