//! The HID protocol codec: golden bytes, round trips, every refusal, the descriptor against the codec's lengths,
//! and property tests on random bytes. Case counts: 20 000 fully random byte strings per report kind, 20 000
//! with a valid header and random body per kind, 5 000 valid reports round-tripped per kind (90 000 in all).

use lifelike_firmware::protocol::*;
use proptest::prelude::*;

const FW: FirmwareVersion = FIRMWARE_VERSION;

fn ev(kind: EventKind, button: u8) -> ButtonEvent {
    ButtonEvent { kind, button }
}

fn events(list: &[ButtonEvent]) -> EventList {
    let mut out = EventList::default();
    for &e in list {
        assert!(out.push(e));
    }
    out
}

#[test]
fn firmware_version_is_the_crate_version() {
    assert_eq!(FIRMWARE_VERSION.to_string(), env!("CARGO_PKG_VERSION"));
}

#[test]
fn golden_input_report_bytes() {
    let report = InputReport {
        firmware: FirmwareVersion { major: 1, minor: 2, patch: 3 },
        sequence: 0x1234,
        buttons: 0b101,
        host_lost: true,
        events: events(&[ev(EventKind::Press, 0), ev(EventKind::DoublePress, 2)]),
    };
    let bytes = [1, PROTOCOL_VERSION, 1, 2, 3, 0x34, 0x12, 0b101, 1, 2, 1, 0, 3, 2, 0, 0, 0, 0];
    assert_eq!(report.encode(), bytes);
    assert_eq!(InputReport::decode(&bytes), Ok(report));
}

#[test]
fn golden_output_report_bytes() {
    let report = OutputReport { state: BoothState::Countdown, progress: 0, brightness: 200, countdown_s: 3 };
    let bytes = [2, PROTOCOL_VERSION, 2, 0, 200, 3, 0, 0];
    assert_eq!(report.encode(), bytes);
    assert_eq!(OutputReport::decode(&bytes), Ok(report));
}

#[test]
fn every_state_and_event_kind_round_trips() {
    for state in BoothState::ALL {
        let report = OutputReport { state, progress: 100, brightness: 7, countdown_s: 9 };
        assert_eq!(OutputReport::decode(&report.encode()), Ok(report));
    }
    for kind in [EventKind::Press, EventKind::LongPress, EventKind::DoublePress] {
        for button in 0..MAX_BUTTONS as u8 {
            let report = InputReport {
                firmware: FW,
                sequence: u16::MAX,
                buttons: 0xFF,
                host_lost: false,
                events: events(&[ev(kind, button); MAX_EVENTS_PER_REPORT]),
            };
            assert_eq!(InputReport::decode(&report.encode()), Ok(report));
        }
    }
    let mut full = events(&[ev(EventKind::Press, 0); MAX_EVENTS_PER_REPORT]);
    assert!(!full.push(ev(EventKind::Press, 1)), "a fifth event does not fit");
}

#[test]
fn every_malformed_field_is_refused_with_its_reason() {
    let good_in = InputReport {
        firmware: FW,
        sequence: 1,
        buttons: 0,
        host_lost: false,
        events: events(&[ev(EventKind::Press, 1)]),
    }
    .encode();
    let good_out = OutputReport { state: BoothState::Working, progress: 40, brightness: 90, countdown_s: 0 }.encode();
    let with = |base: &[u8], at: usize, value: u8| {
        let mut b = base.to_vec();
        b[at] = value;
        b
    };
    use DecodeError as E;
    let cases_in: Vec<(Vec<u8>, DecodeError)> = vec![
        (vec![], E::Length { expected: INPUT_REPORT_LEN, got: 0 }),
        (vec![1], E::Length { expected: INPUT_REPORT_LEN, got: 1 }),
        (good_in[..17].to_vec(), E::Length { expected: INPUT_REPORT_LEN, got: 17 }),
        ([&good_in[..], &[0]].concat(), E::Length { expected: INPUT_REPORT_LEN, got: 19 }),
        (with(&good_in, 0, OUTPUT_REPORT_ID), E::ReportId { expected: INPUT_REPORT_ID, got: OUTPUT_REPORT_ID }),
        (with(&good_in, 1, 9), E::Version { expected: PROTOCOL_VERSION, got: 9 }),
        // A report of another version is named as such whatever its length.
        (vec![1, 9, 0], E::Version { expected: PROTOCOL_VERSION, got: 9 }),
        (with(&good_in, 8, 2), E::Flags(2)),
        (with(&good_in, 9, 5), E::EventCount(5)),
        (with(&good_in, 10, 0), E::EventKind(0)),
        (with(&good_in, 10, 4), E::EventKind(4)),
        (with(&good_in, 11, 8), E::Button(8)),
        (with(&good_in, 12, 1), E::Padding { offset: 12 }),
        (with(&good_in, 17, 1), E::Padding { offset: 17 }),
    ];
    for (bytes, error) in cases_in {
        assert_eq!(InputReport::decode(&bytes), Err(error), "{bytes:?}");
    }
    let cases_out: Vec<(Vec<u8>, DecodeError)> = vec![
        (vec![], E::Length { expected: OUTPUT_REPORT_LEN, got: 0 }),
        (good_out[..7].to_vec(), E::Length { expected: OUTPUT_REPORT_LEN, got: 7 }),
        (with(&good_out, 0, INPUT_REPORT_ID), E::ReportId { expected: OUTPUT_REPORT_ID, got: INPUT_REPORT_ID }),
        (with(&good_out, 1, 0), E::Version { expected: PROTOCOL_VERSION, got: 0 }),
        (with(&good_out, 2, 7), E::State(7)),
        (with(&good_out, 3, 101), E::Progress(101)),
        (with(&with(&good_out, 2, BoothState::Countdown as u8), 5, 0), E::Countdown),
        (with(&good_out, 6, 1), E::Padding { offset: 6 }),
        (with(&good_out, 7, 255), E::Padding { offset: 7 }),
    ];
    for (bytes, error) in cases_out {
        assert_eq!(OutputReport::decode(&bytes), Err(error), "{bytes:?}");
    }
}

/// Per report id: (input bits, output bits), from walking the descriptor's short items (HID 1.11, 6.2.2).
fn walk_descriptor(desc: &[u8]) -> (u16, Vec<(u8, u32, u32)>) {
    let (mut page, mut id, mut size, mut count, mut depth) = (0u32, 0u8, 0u32, 0u32, 0i32);
    let mut reports: Vec<(u8, u32, u32)> = Vec::new();
    let mut i = 0;
    while i < desc.len() {
        let prefix = desc[i];
        let len = [0, 1, 2, 4][usize::from(prefix & 3)];
        let data = desc[i + 1..i + 1 + len].iter().rev().fold(0u32, |v, &b| (v << 8) | u32::from(b));
        let (kind, tag) = ((prefix >> 2) & 3, prefix >> 4);
        let mut add = |input: bool| {
            let bits = size * count;
            match reports.iter_mut().find(|r| r.0 == id) {
                Some(r) if input => r.1 += bits,
                Some(r) => r.2 += bits,
                None => reports.push(if input { (id, bits, 0) } else { (id, 0, bits) }),
            }
        };
        match (kind, tag) {
            (0, 0x8) => add(true),
            (0, 0x9) => add(false),
            (0, 0xA) => depth += 1,
            (0, 0xC) => depth -= 1,
            (1, 0x0) => page = data,
            (1, 0x7) => size = data,
            (1, 0x8) => id = data as u8,
            (1, 0x9) => count = data,
            (1, 0x2) => assert_eq!(data, 255, "logical maximum"),
            _ => {}
        }
        i += 1 + len;
    }
    assert_eq!(depth, 0, "collections balanced");
    (page as u16, reports)
}

#[test]
fn report_descriptor_matches_the_codec() {
    let (page, reports) = walk_descriptor(&REPORT_DESCRIPTOR);
    assert_eq!(page, VENDOR_USAGE_PAGE);
    assert!((0xFF00..=0xFFFF).contains(&page), "vendor-defined page");
    let bits = |n: usize| 8 * (n as u32 - 1);
    assert_eq!(
        reports,
        vec![(INPUT_REPORT_ID, bits(INPUT_REPORT_LEN), 0), (OUTPUT_REPORT_ID, 0, bits(OUTPUT_REPORT_LEN))]
    );
}

fn event_strategy() -> impl Strategy<Value = ButtonEvent> {
    (prop_oneof![Just(EventKind::Press), Just(EventKind::LongPress), Just(EventKind::DoublePress)], 0..8u8)
        .prop_map(|(kind, button)| ButtonEvent { kind, button })
}

fn input_strategy() -> impl Strategy<Value = InputReport> {
    (any::<(u8, u8, u8)>(), any::<u16>(), any::<u8>(), any::<bool>(), prop::collection::vec(event_strategy(), 0..=4))
        .prop_map(|((major, minor, patch), sequence, buttons, host_lost, list)| InputReport {
            firmware: FirmwareVersion { major, minor, patch },
            sequence,
            buttons,
            host_lost,
            events: events(&list),
        })
}

fn output_strategy() -> impl Strategy<Value = OutputReport> {
    (0..7u8, 0..=100u8, any::<u8>(), 1..=255u8).prop_map(|(state, progress, brightness, countdown_s)| OutputReport {
        state: BoothState::from_u8(state).unwrap(),
        progress,
        brightness,
        countdown_s,
    })
}

/// Refusals that a well-framed report must not get.
fn past_header(e: DecodeError) -> bool {
    !matches!(e, DecodeError::Length { .. } | DecodeError::ReportId { .. } | DecodeError::Version { .. })
}

/// A valid header (id, version) and length with a random body, so the checks past the header are reached.
fn framed(id: u8, len: usize) -> impl Strategy<Value = Vec<u8>> {
    prop::collection::vec(any::<u8>(), len - 2).prop_map(move |body| [&[id, PROTOCOL_VERSION][..], &body].concat())
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 20_000, failure_persistence: None, ..ProptestConfig::default() })]

    /// Anything accepted is canonical (re-encodes to the same bytes); everything else is an error, never a panic.
    #[test]
    fn random_bytes_input(bytes in prop::collection::vec(any::<u8>(), 0..64)) {
        if let Ok(report) = InputReport::decode(&bytes) {
            prop_assert_eq!(&report.encode()[..], &bytes[..]);
        }
    }

    #[test]
    fn random_bytes_output(bytes in prop::collection::vec(any::<u8>(), 0..64)) {
        if let Ok(report) = OutputReport::decode(&bytes) {
            prop_assert_eq!(&report.encode()[..], &bytes[..]);
        }
    }

    #[test]
    fn random_body_input(bytes in framed(INPUT_REPORT_ID, INPUT_REPORT_LEN)) {
        match InputReport::decode(&bytes) {
            Ok(report) => prop_assert_eq!(&report.encode()[..], &bytes[..]),
            Err(e) => prop_assert!(past_header(e), "{:?}", e),
        }
    }

    #[test]
    fn random_body_output(bytes in framed(OUTPUT_REPORT_ID, OUTPUT_REPORT_LEN)) {
        match OutputReport::decode(&bytes) {
            Ok(report) => prop_assert_eq!(&report.encode()[..], &bytes[..]),
            Err(e) => prop_assert!(past_header(e), "{:?}", e),
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 5_000, failure_persistence: None, ..ProptestConfig::default() })]

    #[test]
    fn valid_input_reports_round_trip(report in input_strategy()) {
        prop_assert_eq!(InputReport::decode(&report.encode()), Ok(report));
    }

    #[test]
    fn valid_output_reports_round_trip(report in output_strategy()) {
        prop_assert_eq!(OutputReport::decode(&report.encode()), Ok(report));
    }
}
