//! The booth's side of the controller against the simulated controller (the firmware's logic on the host):
//! commands from presses, the ring following the booth, unplug/replug, a missing controller, protocol versions,
//! and a bounded fuzz of the report parser (2 000 proptest cases of 0 to 24 reports each, about 24 000 reports).

use lifelike_appliance::controller::hid::HidapiTransport;
use lifelike_appliance::controller::sim::{LEDS, SimulatedController};
use lifelike_appliance::controller::{
    BoothCommand, BoothState, ButtonEvent, ControllerLink, ControllerTransport, EventKind, Light, LinkConfig,
    LinkError, Notice, Poll, command_for,
};
use lifelike_firmware::protocol::{FIRMWARE_VERSION, InputReport, OUTPUT_REPORT_LEN, OutputReport, PROTOCOL_VERSION};
use lifelike_firmware::ring::{COUNTDOWN_COLOUR, DONE_COLOUR};
use lifelike_firmware::{Config, Rgb};
use proptest::prelude::*;

/// The booth's clock and the controller's, advanced together in 10 ms polls as the daemon would.
struct Rig {
    sim: SimulatedController,
    link: ControllerLink<lifelike_appliance::controller::sim::SimulatedTransport>,
    now_ms: u64,
    log: Poll,
}

impl Rig {
    fn new() -> Self {
        let sim = SimulatedController::new(Config::default());
        let link = ControllerLink::new(sim.transport(), LinkConfig::default());
        Rig { sim, link, now_ms: 0, log: Poll::default() }
    }

    /// Runs `ms` (a multiple of 10), polling the link every 10 ms; returns what those polls brought.
    fn run(&mut self, ms: u64) -> Poll {
        let mut out = Poll::default();
        for _ in 0..ms / 10 {
            self.sim.advance(10);
            self.now_ms += 10;
            let poll = self.link.poll(self.now_ms);
            out.commands.extend(poll.commands.iter().copied());
            out.events.extend(poll.events.iter().copied());
            out.notices.extend(poll.notices.iter().cloned());
            self.log.notices.extend(poll.notices);
        }
        out
    }
}

#[test]
fn a_press_starts_a_visit_and_the_ring_follows_the_booth() {
    let mut rig = Rig::new();
    let first = rig.run(100);
    assert_eq!(first.notices, vec![Notice::Connected { firmware: Some(FIRMWARE_VERSION) }]);
    assert_eq!(rig.link.firmware(), Some(FIRMWARE_VERSION));
    assert_eq!(rig.sim.shown(), BoothState::Ready);

    // A bouncy 120 ms press on the guest button: one Start, once the double-press window has passed.
    rig.sim.press(0, 120);
    let poll = rig.run(400);
    assert_eq!(poll.events, vec![ButtonEvent { kind: EventKind::Press, button: 0 }]);
    assert_eq!(poll.commands, vec![BoothCommand::Start]);

    rig.link.set_light(Light::countdown(3));
    rig.run(10);
    assert_eq!(rig.sim.shown(), BoothState::Countdown);
    assert_eq!(rig.sim.ring(), [COUNTDOWN_COLOUR; LEDS].map(|c| scale(c, 200)), "full ring at the brightness");
    // An impatient guest presses during the countdown: Capture.
    rig.sim.press(0, 80);
    assert_eq!(rig.run(400).commands, vec![BoothCommand::Capture]);

    for light in [Light::of(BoothState::HoldStill), Light::working(40), Light::working(90), Light::of(BoothState::Done)]
    {
        rig.link.set_light(light);
        rig.run(100);
    }
    assert_eq!(rig.sim.ring(), [scale(DONE_COLOUR, 200); LEDS]);
    // Staff hold the button in Done: export again.
    rig.sim.press(0, 1600);
    assert_eq!(rig.run(100).commands, vec![BoothCommand::Export]);
    // A double press in Done starts the next guest.
    rig.sim.press(0, 50);
    rig.sim.advance(100);
    rig.sim.press(0, 50);
    assert_eq!(rig.run(400).commands, vec![BoothCommand::Start]);

    let states: Vec<BoothState> = rig.sim.shown_history().into_iter().map(|s| s.1).collect();
    use BoothState::*;
    assert_eq!(states, vec![Off, Ready, Countdown, HoldStill, Working, Done]);
    assert!(rig.sim.refused().is_empty());
    assert!(!rig.log.notices.iter().any(|n| matches!(n, Notice::Missed { .. } | Notice::Malformed(_))));
}

fn scale(c: Rgb, brightness: u32) -> Rgb {
    let f = |v: u8| ((u32::from(v) * brightness + 127) / 255) as u8;
    Rgb::new(f(c.r), f(c.g), f(c.b))
}

#[test]
fn keepalives_hold_off_the_watchdog_and_a_stalled_booth_trips_it() {
    let mut rig = Rig::new();
    rig.link.set_light(Light::working(10));
    rig.run(10_000);
    assert_eq!(rig.sim.shown(), BoothState::Working, "keep-alives every 500 ms");
    // The daemon stops polling (hung) after its last keep-alive at 9 510 ms (the first went out at 10 ms); the
    // controller goes on alone and falls back to error 3 s after it.
    rig.sim.advance(2_500);
    assert_eq!(rig.sim.shown(), BoothState::Working);
    rig.sim.advance(20);
    assert_eq!(rig.sim.shown(), BoothState::Error);
    // The daemon wakes: it hears that the controller lost it, and the ring is back at once. The booth's clock was
    // held (no keep-alive is due), so it is the controller's host-lost flag that makes the link re-send now.
    let poll = rig.run(10);
    assert!(poll.notices.contains(&Notice::ControllerLostHost), "{:?}", poll.notices);
    assert_eq!(rig.sim.shown(), BoothState::Working);
}

#[test]
fn unplug_and_replug_reconnects_and_restores_the_ring() {
    let mut rig = Rig::new();
    rig.link.set_light(Light::of(BoothState::Done));
    rig.run(200);
    rig.sim.unplug();
    let poll = rig.run(3000);
    assert_eq!(poll.notices.len(), 1, "{:?}", poll.notices);
    assert!(matches!(poll.notices[0], Notice::Disconnected { .. }));
    assert!(!rig.link.is_connected());
    // Presses on an unplugged controller go nowhere.
    rig.sim.press(0, 100);
    assert!(rig.run(500).commands.is_empty());

    rig.sim.plug();
    assert_eq!(rig.sim.shown(), BoothState::Off, "the firmware rebooted");
    let poll = rig.run(1100);
    assert!(poll.notices.contains(&Notice::Connected { firmware: Some(FIRMWARE_VERSION) }), "{:?}", poll.notices);
    assert_eq!(rig.sim.shown(), BoothState::Done, "state re-sent on reconnect");
    rig.sim.press(0, 100);
    assert_eq!(rig.run(500).commands, vec![BoothCommand::Start]);
}

#[test]
fn a_controller_missing_from_the_start_is_one_warning() {
    let sim = SimulatedController::new(Config::default());
    sim.unplug();
    let mut link = ControllerLink::new(sim.transport(), LinkConfig::default());
    let mut notices = Vec::new();
    for t in (0..10_000).step_by(10) {
        notices.extend(link.poll(t).notices);
    }
    assert_eq!(notices, vec![Notice::Missing { reason: None }]);
    assert!(notices[0].to_string().contains("touchscreen works alone"));
    sim.plug();
    let mut connected = false;
    for t in (10_000..11_100).step_by(10) {
        sim.advance(10);
        connected |= link.poll(t).notices.iter().any(|n| matches!(n, Notice::Connected { .. }));
    }
    assert!(connected && link.is_connected());
}

#[test]
fn hidapi_without_a_controller_is_a_warning_not_an_error() {
    // This machine has no controller (and no hidraw at all): the real transport must say so and carry on.
    let mut link = ControllerLink::new(HidapiTransport::new(), LinkConfig::default());
    let first = link.poll(0);
    assert_eq!(first.notices.len(), 1, "{:?}", first.notices);
    assert!(matches!(first.notices[0], Notice::Missing { .. }), "{:?}", first.notices);
    assert!(!link.is_connected());
    // It looks again after the retry time, quietly.
    assert!(link.poll(500).notices.is_empty());
    assert!(link.poll(1500).notices.is_empty());
}

/// A transport that replays scripted input reports and records what was sent.
#[derive(Default)]
struct Scripted {
    inbox: std::collections::VecDeque<Vec<u8>>,
    sent: Vec<Vec<u8>>,
}

impl ControllerTransport for Scripted {
    fn connect(&mut self) -> Result<bool, LinkError> {
        Ok(true)
    }
    fn send(&mut self, report: &[u8]) -> Result<(), LinkError> {
        self.sent.push(report.to_vec());
        Ok(())
    }
    fn receive(&mut self) -> Result<Option<Vec<u8>>, LinkError> {
        Ok(self.inbox.pop_front())
    }
    fn disconnect(&mut self) {}
}

fn input(sequence: u16, events: &[ButtonEvent]) -> InputReport {
    let mut list = lifelike_firmware::protocol::EventList::default();
    for &e in events {
        list.push(e);
    }
    InputReport { firmware: FIRMWARE_VERSION, sequence, buttons: 0, host_lost: false, events: list }
}

const PRESS: ButtonEvent = ButtonEvent { kind: EventKind::Press, button: 0 };

#[test]
fn another_protocol_version_is_ignored_with_one_warning() {
    let mut link = ControllerLink::new(Scripted::default(), LinkConfig::default());
    for seq in 0..3 {
        let mut bytes = input(seq, &[PRESS]).encode();
        bytes[1] = PROTOCOL_VERSION + 1;
        link.transport_mut().inbox.push_back(bytes.to_vec());
    }
    let poll = link.poll(0);
    assert!(poll.commands.is_empty());
    assert_eq!(poll.notices[1..], [Notice::Incompatible { controller: PROTOCOL_VERSION + 1 }]);
    assert!(poll.notices[1].to_string().contains("update"));
    // The booth still speaks its own version to it.
    let sent = OutputReport::decode(&link.transport_mut().sent[0]).unwrap();
    assert_eq!(sent.state, BoothState::Ready);
}

#[test]
fn lost_reports_and_malformed_ones_are_reported() {
    let mut link = ControllerLink::new(Scripted::default(), LinkConfig::default());
    let inbox = &mut link.transport_mut().inbox;
    inbox.push_back(input(65_534, &[]).encode().to_vec());
    inbox.push_back(input(65_535, &[]).encode().to_vec());
    inbox.push_back(input(2, &[PRESS]).encode().to_vec()); // 0 and 1 lost across the wrap
    inbox.push_back(vec![1, PROTOCOL_VERSION, 0]);
    let poll = link.poll(0);
    assert_eq!(poll.commands, vec![BoothCommand::Start]);
    assert_eq!(poll.notices[1], Notice::Missed { reports: 2 });
    assert!(matches!(poll.notices[2], Notice::Malformed(_)));
}

#[test]
fn every_gesture_in_every_state_maps_as_the_table_says() {
    use BoothCommand::*;
    use BoothState as S;
    use EventKind as K;
    let expected = |kind, state| match (kind, state) {
        (K::Press | K::DoublePress, S::Ready | S::Done) => Some(Start),
        (K::Press | K::DoublePress, S::Countdown) => Some(Capture),
        (K::LongPress, S::Done) => Some(Export),
        (K::LongPress, S::Error) => Some(Start),
        _ => None,
    };
    let mut commands = 0;
    for state in BoothState::ALL {
        for kind in [K::Press, K::LongPress, K::DoublePress] {
            for button in 0..2 {
                let got = command_for(ButtonEvent { kind, button }, state);
                assert_eq!(got, expected(kind, state), "{kind:?} in {state:?}");
                commands += usize::from(got.is_some());
            }
        }
    }
    // Working, HoldStill and Off ignore the button entirely.
    assert_eq!(commands, 2 * 8);
}

#[test]
fn every_light_becomes_a_report_the_firmware_accepts() {
    for state in BoothState::ALL {
        for (progress, countdown_s) in [(0, 0), (100, 1), (250, 255)] {
            let report = Light { state, progress, countdown_s }.report(77).encode();
            assert_eq!(report.len(), OUTPUT_REPORT_LEN);
            let decoded = OutputReport::decode(&report).unwrap_or_else(|e| panic!("{state:?}: {e}"));
            assert_eq!((decoded.state, decoded.brightness), (state, 77));
            assert!(decoded.progress <= 100);
        }
    }
}

/// Random blobs, mutated valid reports and valid ones, mixed.
fn report_bytes() -> impl Strategy<Value = Vec<u8>> {
    let valid = (any::<u16>(), prop::collection::vec((1..=3u8, 0..8u8), 0..=4)).prop_map(|(seq, events)| {
        let list: Vec<ButtonEvent> =
            events.into_iter().map(|(k, b)| ButtonEvent { kind: EventKind::from_u8(k).unwrap(), button: b }).collect();
        input(seq, &list).encode().to_vec()
    });
    let mutated = (valid.clone(), any::<prop::sample::Index>(), any::<u8>()).prop_map(|(mut bytes, at, value)| {
        let i = at.index(bytes.len());
        bytes[i] = value;
        bytes
    });
    prop_oneof![prop::collection::vec(any::<u8>(), 0..40), mutated, valid]
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 2_000, failure_persistence: None, ..ProptestConfig::default() })]

    /// Whatever the device sends, the link never panics, and commands come only from reports the codec accepts.
    #[test]
    fn fuzz_the_report_parser(reports in prop::collection::vec(report_bytes(), 0..=24), state in 0..7u8) {
        let state = BoothState::from_u8(state).unwrap();
        let mut link = ControllerLink::new(Scripted::default(), LinkConfig::default());
        link.set_light(Light::of(state));
        let expected: Vec<BoothCommand> = reports
            .iter()
            .filter_map(|b| InputReport::decode(b).ok())
            .flat_map(|r| r.events.iter().collect::<Vec<_>>())
            .filter_map(|e| command_for(e, state))
            .collect();
        link.transport_mut().inbox.extend(reports);
        let poll = link.poll(0);
        prop_assert_eq!(poll.commands, expected);
    }
}
