//! Host tests of the controller's logic: debouncing, gestures, the ring's frames (golden values worked out by hand
//! from the formulas in ring.rs), the host watchdog, and the no_std/no-alloc promise.

use lifelike_firmware::debounce::Debouncer;
use lifelike_firmware::gesture::{GestureTiming, Gestures};
use lifelike_firmware::protocol::{InputReport, OutputReport};
use lifelike_firmware::ring::{COUNTDOWN_COLOUR, DONE_COLOUR, ERROR_COLOUR, HOLD_STILL_COLOUR, WORKING_COLOUR};
use lifelike_firmware::watchdog::HostWatchdog;
use lifelike_firmware::{BoothState, ButtonEvent, Config, Controller, EventKind, Rgb, Scene};

/// Raw contact levels as (time the level starts, level); runs a debouncer at 1 kHz from the first time to `end`
/// and returns the debounced edges with their times.
fn debounce(window_ms: u32, start: u32, levels: &[(u32, bool)], end: u32) -> Vec<(u32, bool)> {
    let mut d = Debouncer::new(window_ms, start);
    let mut edges = Vec::new();
    let mut t = start;
    while t != end {
        let raw =
            levels.iter().rev().find(|(at, _)| at.wrapping_sub(start) <= t.wrapping_sub(start)).is_some_and(|l| l.1);
        if let Some(level) = d.update(raw, t) {
            edges.push((t, level));
        }
        t = t.wrapping_add(1);
    }
    edges
}

#[test]
fn clean_press_is_reported_one_window_after_each_edge() {
    let edges = debounce(20, 0, &[(100, true), (300, false)], 500);
    assert_eq!(edges, vec![(120, true), (320, false)]);
}

#[test]
fn bursts_of_short_bounces_give_one_edge_per_real_change() {
    // Closing: 8 bounces of 3 ms over 45 ms (more than twice the window), then held; opening bounces the same way.
    let mut levels = Vec::new();
    for k in 0..15 {
        levels.push((100 + 3 * k, k % 2 == 0));
    }
    levels.push((145, true));
    for k in 0..15 {
        levels.push((400 + 3 * k, k % 2 == 1));
    }
    levels.push((445, false));
    let edges = debounce(20, 0, &levels, 700);
    // Each change counts 20 ms after the burst's last bounce (at 142 and 442).
    assert_eq!(edges, vec![(162, true), (462, false)]);
}

#[test]
fn glitch_shorter_than_the_window_is_ignored_and_one_as_long_passes() {
    // Held, with a dropout of 19 or 20 ms (the window): still one press.
    let edges = debounce(20, 0, &[(100, true), (200, false), (219, true), (400, false)], 600);
    assert_eq!(edges, vec![(120, true), (420, false)]);
    let edges = debounce(20, 0, &[(100, true), (200, false), (220, true), (400, false)], 600);
    assert_eq!(edges, vec![(120, true), (420, false)]);
    // A 21 ms dropout outlasts the window: indistinguishable from a real release and re-press, so it passes.
    let edges = debounce(20, 0, &[(100, true), (200, false), (221, true), (400, false)], 600);
    assert_eq!(edges, vec![(120, true), (220, false), (241, true), (420, false)]);
}

#[test]
fn bounce_longer_than_the_window_on_a_slow_switch_needs_a_longer_window() {
    // A worn switch whose bounces last 30 ms each: a 20 ms window lets them through as presses, a 40 ms one does not.
    let levels = [(100, true), (130, false), (160, true), (190, false), (220, true), (600, false)];
    let short = debounce(20, 0, &levels, 800);
    assert_eq!(short.len(), 6, "{short:?}");
    assert_eq!(debounce(40, 0, &levels, 800), vec![(260, true), (640, false)]);
}

#[test]
fn debouncing_is_unaffected_by_the_clock_wrapping() {
    let start = u32::MAX - 50;
    let edges = debounce(20, start, &[(start.wrapping_add(40), true), (start.wrapping_add(140), false)], 200);
    assert_eq!(edges, vec![(start.wrapping_add(60), true), (start.wrapping_add(160), false)]);
}

const TIMING: GestureTiming = GestureTiming { long_press_ms: 1500, double_press_ms: 300 };

/// Debounced edges into the gesture recogniser, ticked every ms up to `end`.
fn gestures(edges: &[(u32, bool)], end: u32) -> Vec<(u32, EventKind)> {
    let mut g = Gestures::new(TIMING);
    let mut out = Vec::new();
    for t in 0..end {
        if let Some(&(_, level)) = edges.iter().find(|e| e.0 == t) {
            out.extend(g.on_edge(level, t).map(|e| (t, e)));
        }
        out.extend(g.tick(t).map(|e| (t, e)));
    }
    out
}

#[test]
fn every_gesture_kind_at_its_time() {
    // Press: reported once the double-press window after the release has passed.
    assert_eq!(gestures(&[(100, true), (200, false)], 2000), vec![(500, EventKind::Press)]);
    // Long press: while held, once, and nothing at the release.
    assert_eq!(gestures(&[(100, true), (3000, false)], 4000), vec![(1600, EventKind::LongPress)]);
    // Double press: at the second press; its release gives nothing.
    assert_eq!(
        gestures(&[(100, true), (200, false), (450, true), (500, false)], 2000),
        vec![(450, EventKind::DoublePress)]
    );
    // The second press at exactly the window still counts as a double, one ms later it is a new press.
    assert_eq!(
        gestures(&[(100, true), (200, false), (500, true), (550, false)], 2000),
        vec![(500, EventKind::DoublePress)]
    );
    assert_eq!(
        gestures(&[(100, true), (200, false), (501, true), (550, false)], 2000),
        vec![(500, EventKind::Press), (850, EventKind::Press)]
    );
    // Tap then hold: the hold is the second press of a double and does not also become a long press.
    assert_eq!(
        gestures(&[(100, true), (200, false), (300, true), (3000, false)], 4000),
        vec![(300, EventKind::DoublePress)]
    );
    // Triple press: a double, then a new single.
    assert_eq!(
        gestures(&[(100, true), (150, false), (250, true), (300, false), (400, true), (450, false)], 2000),
        vec![(250, EventKind::DoublePress), (750, EventKind::Press)]
    );
}

#[test]
fn zero_double_press_window_reports_presses_at_release() {
    let mut g = Gestures::new(GestureTiming { long_press_ms: 1500, double_press_ms: 0 });
    assert_eq!(g.on_edge(true, 10), None);
    assert_eq!(g.on_edge(false, 50), Some(EventKind::Press));
    assert_eq!(g.tick(51), None);
}

/// A controller with 2 buttons on the default config, stepped at 1 kHz, its input reports collected.
struct Bench {
    c: Controller<2>,
    t: u32,
    events: Vec<(u32, ButtonEvent)>,
    reports: Vec<InputReport>,
}

impl Bench {
    fn new() -> Self {
        Bench { c: Controller::new(Config::default(), 0), t: 0, events: Vec::new(), reports: Vec::new() }
    }

    /// Runs until `until` with raw contact levels `raw`, feeding the host's keep-alive every 500 ms when `host`.
    fn run(&mut self, until: u32, raw: u8, host: Option<OutputReport>) {
        while self.t < until {
            self.t += 1;
            if let Some(report) = host.filter(|_| self.t.is_multiple_of(500)) {
                self.c.on_output_report(&report.encode(), self.t).unwrap();
            }
            self.c.step(self.t, raw);
            if let Some(bytes) = self.c.poll_input_report(self.t) {
                let report = InputReport::decode(&bytes).unwrap();
                self.events.extend(report.events.iter().map(|e| (self.t, e)));
                self.reports.push(report);
            }
        }
    }
}

const READY: OutputReport = OutputReport { state: BoothState::Ready, progress: 0, brightness: 255, countdown_s: 0 };

#[test]
fn controller_reports_every_event_kind_with_its_button() {
    let mut b = Bench::new();
    let host = Some(READY);
    b.run(1000, 0b00, host);
    // Button 0: a bouncy 100 ms press. Closing bounce 1000-1006, then held until 1100.
    for k in 0..6 {
        b.run(1001 + k, if k % 2 == 0 { 0b01 } else { 0b00 }, host);
    }
    b.run(1100, 0b01, host);
    b.run(3000, 0b00, host);
    // Button 1: held 2 s.
    b.run(5000, 0b10, host);
    b.run(6000, 0b00, host);
    // Button 0: double press.
    b.run(6100, 0b01, host);
    b.run(6200, 0b00, host);
    b.run(6300, 0b01, host);
    b.run(6400, 0b00, host);
    b.run(8000, 0b00, host);
    // Each `run` sets its level from the ms after the previous one ended.
    let ev = |kind, button| ButtonEvent { kind, button };
    assert_eq!(
        b.events,
        vec![
            // Last bounce at 1007: down at 1027; released at 1101: up at 1121, the press 300 ms later.
            (1421, ev(EventKind::Press, 0)),
            // Closed at 3001: down at 3021, long press 1500 ms later.
            (4521, ev(EventKind::LongPress, 1)),
            // Second press closed at 6201: down at 6221.
            (6221, ev(EventKind::DoublePress, 0)),
        ]
    );
    // One report per change or heartbeat, numbered without gaps, all from this firmware.
    assert!(b.reports.windows(2).all(|w| w[1].sequence == w[0].sequence.wrapping_add(1)));
    assert!(b.reports.iter().all(|r| r.firmware == lifelike_firmware::protocol::FIRMWARE_VERSION && !r.host_lost));
    let held_1 = b.reports.iter().find(|r| r.buttons == 0b10).expect("button 1 seen held");
    assert!(held_1.events.is_empty());
}

#[test]
fn heartbeat_reports_come_when_nothing_happens() {
    let mut b = Bench::new();
    b.run(5000, 0, Some(READY));
    // One at boot, then one per second.
    assert_eq!(b.reports.len(), 1 + 4, "{:?}", b.reports.len());
}

#[test]
fn queued_events_survive_a_host_that_stops_reading() {
    let mut c: Controller<1> = Controller::new(Config::default(), 0);
    let mut t = 0;
    // 20 double presses (40 taps) with nobody reading: the queue holds 16.
    for _ in 0..40 {
        for _ in 0..60 {
            t += 1;
            c.step(t, 1);
        }
        for _ in 0..60 {
            t += 1;
            c.step(t, 0);
        }
    }
    for _ in 0..1000 {
        t += 1;
        c.step(t, 0);
    }
    let mut seen = 0;
    while let Some(bytes) = c.poll_input_report(t) {
        let report = InputReport::decode(&bytes).unwrap();
        if report.events.is_empty() {
            break;
        }
        seen += report.events.len();
    }
    assert_eq!(seen, 16);
    assert_eq!(c.dropped_events(), 20 - 16);
}

fn scene(state: BoothState, elapsed_ms: u32) -> Scene {
    Scene { state, elapsed_ms, progress: 0, countdown_s: 3, brightness: 255 }
}

fn all(c: Rgb) -> [Rgb; 8] {
    [c; 8]
}

/// `k` LEDs of `on`, one of `edge`, the rest off.
fn fill(k: usize, on: Rgb, edge: Rgb) -> [Rgb; 8] {
    let mut out = [Rgb::OFF; 8];
    out[..k].fill(on);
    if k < 8 {
        out[k] = edge;
    }
    out
}

#[test]
fn golden_ready_pulse() {
    // Level 32 + 223 * triangle(t) over 2 s; colour (40, 90, 255) * level / 255, rounded.
    assert_eq!(scene(BoothState::Ready, 0).frame::<8>(), all(Rgb::new(5, 11, 32)));
    assert_eq!(scene(BoothState::Ready, 500).frame::<8>(), all(Rgb::new(22, 50, 143)));
    assert_eq!(scene(BoothState::Ready, 1000).frame::<8>(), all(Rgb::new(40, 90, 255)));
    assert_eq!(scene(BoothState::Ready, 1500).frame::<8>(), all(Rgb::new(22, 50, 143)));
    assert_eq!(scene(BoothState::Ready, 2000).frame::<8>(), all(Rgb::new(5, 11, 32)));
    let dim = Scene { brightness: 128, ..scene(BoothState::Ready, 1000) };
    assert_eq!(dim.frame::<8>(), all(Rgb::new(20, 45, 128)));
}

#[test]
fn golden_countdown_sweep() {
    // 3 s over 8 LEDs: the ring empties from LED 7 toward LED 0.
    assert_eq!(scene(BoothState::Countdown, 0).frame::<8>(), all(COUNTDOWN_COLOUR));
    // 2/3 left: 5 1/3 LEDs, the sixth at 85/255.
    assert_eq!(scene(BoothState::Countdown, 1000).frame::<8>(), fill(5, COUNTDOWN_COLOUR, Rgb::new(85, 47, 0)));
    assert_eq!(scene(BoothState::Countdown, 1500).frame::<8>(), fill(4, COUNTDOWN_COLOUR, Rgb::OFF));
    assert_eq!(scene(BoothState::Countdown, 3000).frame::<8>(), all(Rgb::OFF));
    assert_eq!(scene(BoothState::Countdown, 9000).frame::<8>(), all(Rgb::OFF));
    // A 16-LED ring halfway through a 5 s countdown: 8 LEDs lit.
    let big = Scene { countdown_s: 5, ..scene(BoothState::Countdown, 2500) }.frame::<16>();
    assert_eq!(big.iter().filter(|&&c| c == COUNTDOWN_COLOUR).count(), 8);
    assert!(big[..8].iter().all(|&c| c == COUNTDOWN_COLOUR) && big[8..].iter().all(|&c| c == Rgb::OFF));
}

#[test]
fn golden_hold_still_done_and_error() {
    for t in [0, 777, 60_000] {
        assert_eq!(scene(BoothState::HoldStill, t).frame::<8>(), all(HOLD_STILL_COLOUR));
        assert_eq!(scene(BoothState::Done, t).frame::<8>(), all(DONE_COLOUR));
        assert_eq!(scene(BoothState::Off, t).frame::<8>(), all(Rgb::OFF));
    }
    assert_eq!(Scene { brightness: 100, ..scene(BoothState::HoldStill, 0) }.frame::<8>(), all(Rgb::new(100, 100, 100)));
    // 1 Hz blink, on first.
    for (t, on) in [(0, true), (499, true), (500, false), (999, false), (1000, true), (2600, false)] {
        let expected = if on { ERROR_COLOUR } else { Rgb::OFF };
        assert_eq!(scene(BoothState::Error, t).frame::<8>(), all(expected), "t = {t}");
    }
}

#[test]
fn golden_progress_fill() {
    let at = |progress| Scene { progress, ..scene(BoothState::Working, 1234) }.frame::<8>();
    assert_eq!(at(0), all(Rgb::OFF));
    assert_eq!(at(50), fill(4, WORKING_COLOUR, Rgb::OFF));
    // 30 % of 8 LEDs = 2.4: the third LED at 102/255 of (120, 0, 255).
    assert_eq!(at(30), fill(2, WORKING_COLOUR, Rgb::new(48, 0, 102)));
    assert_eq!(at(100), all(WORKING_COLOUR));
}

#[test]
fn watchdog_trips_after_the_timeout_and_recovers_on_the_next_report() {
    let mut w = HostWatchdog::new(3000, 0);
    assert!(!w.check(2999));
    assert!(w.check(3000));
    // Latched even once the wrapping difference looks small again.
    assert!(w.check(3000u32.wrapping_add(u32::MAX)));
    w.feed(5000);
    assert!(!w.check(7999));
}

#[test]
fn silent_host_gives_the_error_ring_and_the_host_lost_flag() {
    let mut b = Bench::new();
    let working = OutputReport { state: BoothState::Working, progress: 50, brightness: 40, countdown_s: 0 };
    b.run(2000, 0, Some(working));
    assert_eq!(b.c.scene(b.t).state, BoothState::Working);
    // Last keep-alive at 2000; silence from there: error at 5000, at the fallback brightness, blinking from then.
    b.run(4999, 0, None);
    assert_eq!(b.c.scene(b.t).state, BoothState::Working);
    assert!(!b.c.host_lost());
    b.run(5000, 0, None);
    let s = b.c.scene(b.t);
    assert_eq!((s.state, s.elapsed_ms, s.brightness), (BoothState::Error, 0, Config::default().fallback_brightness));
    assert!(b.reports.last().unwrap().host_lost, "the flag goes out at once");
    b.run(5600, 0, None);
    assert_eq!(b.c.scene(b.t).frame::<4>(), [Rgb::OFF; 4], "second half of the blink");
    // The host comes back: its state again, animation from the start, flag cleared.
    b.run(5999, 0, None);
    b.c.on_output_report(&READY.encode(), 6000).unwrap();
    b.run(6000, 0, None);
    let s = b.c.scene(6000);
    assert_eq!((s.state, s.elapsed_ms), (BoothState::Ready, 0));
    assert!(!b.reports.last().unwrap().host_lost);
}

#[test]
fn a_host_that_never_speaks_trips_the_watchdog_too() {
    let mut b = Bench::new();
    b.run(2999, 0, None);
    assert_eq!(b.c.scene(b.t).state, BoothState::Off);
    b.run(3000, 0, None);
    assert_eq!(b.c.scene(b.t).state, BoothState::Error);
}

#[test]
fn refused_output_reports_do_not_feed_the_watchdog() {
    let mut b = Bench::new();
    let mut wrong_version = READY.encode();
    wrong_version[1] = 2;
    for t in (500..=3000).step_by(500) {
        assert!(b.c.on_output_report(&wrong_version, t).is_err());
    }
    b.run(3000, 0, None);
    assert_eq!(b.c.scene(b.t).state, BoothState::Error);
}

#[test]
fn resent_states_keep_their_animation_and_new_countdowns_restart() {
    let mut c: Controller<1> = Controller::new(Config::default(), 0);
    let countdown = OutputReport { state: BoothState::Countdown, progress: 0, brightness: 255, countdown_s: 3 };
    c.on_output_report(&countdown.encode(), 100).unwrap();
    c.on_output_report(&countdown.encode(), 600).unwrap();
    assert_eq!(c.scene(1100).elapsed_ms, 1000);
    c.on_output_report(&OutputReport { countdown_s: 5, ..countdown }.encode(), 1200).unwrap();
    assert_eq!(c.scene(1300).elapsed_ms, 100);
}

#[test]
fn library_is_no_std_without_an_allocator() {
    // The compiler enforces `#![no_std]`; this keeps anyone from quietly adding `alloc` or `std` back.
    let src = concat!(env!("CARGO_MANIFEST_DIR"), "/src");
    let lib = std::fs::read_to_string(format!("{src}/lib.rs")).unwrap();
    assert!(lib.lines().any(|l| l.trim() == "#![no_std]"));
    for entry in std::fs::read_dir(src).unwrap() {
        let text = std::fs::read_to_string(entry.unwrap().path()).unwrap();
        for forbidden in ["extern crate alloc", "extern crate std", "alloc::", "std::"] {
            assert!(!text.contains(forbidden), "{forbidden} in the firmware library");
        }
    }
    let manifest = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/Cargo.toml")).unwrap();
    let deps = manifest.split("[dependencies]").nth(1).map(|s| s.split('[').next().unwrap_or("").trim().to_string());
    assert!(deps.is_none_or(|d| d.is_empty()), "the firmware library has no dependencies");
}
