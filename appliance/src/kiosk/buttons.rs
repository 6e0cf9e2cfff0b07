//! The kiosk's side of the button-and-light controller: the main loop owns one [`Buttons`], polls it every
//! `controller.poll_ms`, shows each daemon state on the ring ([`light_for`]) and turns the controller's
//! [`BoothCommand`]s into the daemon's own events ([`events_for`]), so a button does exactly what the same
//! command over the API would. A missing controller is a warning in the log; the touchscreen path never waits on it.

use super::api::State;
use super::config::ControllerKind;
use super::machine::Event;
use crate::controller::hid::HidapiTransport;
use crate::controller::sim::SimulatedController;
use crate::controller::{BoothCommand, BoothState, ControllerLink, ControllerTransport, Light, LinkConfig, Notice};
use std::time::{Duration, Instant};

/// The ring for a daemon state: ready until the photo, countdown, hold still, working (with the progress), done
/// while the avatar is offered and after it is on the stick, error.
pub fn light_for(state: &State) -> Light {
    match state {
        State::Attract | State::Consent | State::LivePreview { .. } => Light::of(BoothState::Ready),
        State::Countdown { seconds_left } => Light::countdown((*seconds_left).min(u8::MAX as u32) as u8),
        State::Capture => Light::of(BoothState::HoldStill),
        State::Processing { progress, .. } => Light::working((progress.clamp(0.0, 1.0) * 100.0).round() as u8),
        State::Export => Light::working(0),
        State::Preview { .. } | State::Done { .. } => Light::of(BoothState::Done),
        State::Error { .. } => Light::of(BoothState::Error),
    }
}

/// The daemon events a button command stands for in a state, fired in order; empty: nothing to do.
pub fn events_for(command: BoothCommand, state: &State) -> Vec<Event> {
    use BoothCommand as C;
    match (command, state) {
        (C::Start, State::Attract) => vec![Event::Start],
        // Privacy: consent is given on the screen, where the notice is read. A button press here is not consent
        // (nor a decline): whoever pressed it may not be the guest, or may not have read what they agree to.
        (_, State::Consent) => vec![],
        // The ring shows ready while the guest poses: the big button starts the countdown.
        (C::Start, State::LivePreview { .. }) => vec![Event::Capture],
        // A press during the countdown takes the photo now.
        (C::Capture, State::Countdown { .. }) => vec![Event::Capture],
        // The avatar is offered: the button's one forward action is the stick (retake and delete are on the screen).
        (C::Start | C::Export, State::Preview { .. }) => vec![Event::Export],
        // The visit is already closed in Done: leave it, then open the next one.
        (C::Start, State::Done { .. }) => vec![Event::Dismiss, Event::Start],
        // Staff's long press in an error: the way out the error offers (retry the stick, give up a failed visit).
        (C::Start, State::Error { .. }) => vec![Event::Dismiss],
        _ => vec![],
    }
}

/// The controller as the daemon runs it: the link, and for the simulated controller its clock.
pub struct Buttons {
    link: ControllerLink<Box<dyn ControllerTransport>>,
    /// The simulated controller runs on the daemon's clock: advanced by the real time between polls.
    sim: Option<SimulatedController>,
    epoch: Instant,
    sim_ms: u64,
    interval: Duration,
    next_poll: Instant,
}

impl Buttons {
    /// The controller the config names; `sim`: the simulated one to use (a test keeps a handle to press its
    /// button), else a fresh one. None for `kind = "none"`.
    pub fn from_config(kind: ControllerKind, poll: Duration, sim: Option<SimulatedController>) -> Option<Buttons> {
        let (transport, sim): (Box<dyn ControllerTransport>, _) = match kind {
            ControllerKind::None => return None,
            ControllerKind::Hid => (Box::new(HidapiTransport::new()), None),
            ControllerKind::Simulated => {
                let sim = sim.unwrap_or_else(|| SimulatedController::new(lifelike_firmware::Config::default()));
                (Box::new(sim.transport()), Some(sim))
            }
        };
        let now = Instant::now();
        Some(Buttons {
            link: ControllerLink::new(transport, LinkConfig::default()),
            sim,
            epoch: now,
            sim_ms: 0,
            interval: poll,
            next_poll: now,
        })
    }

    /// How long the main loop may wait before the next poll.
    pub fn due_in(&self) -> Duration {
        self.next_poll.saturating_duration_since(Instant::now())
    }

    /// Shows `state` on the ring; a change is sent at the next poll, which is made due now so that even a state
    /// that lasts a few milliseconds (an export to a fast stick) reaches the ring.
    pub fn show(&mut self, state: &State) {
        let light = light_for(state);
        if light != self.link.light() {
            self.link.set_light(light);
            self.next_poll = Instant::now();
        }
    }

    /// Polls if due: the commands the buttons gave, and what to log.
    pub fn poll(&mut self) -> (Vec<BoothCommand>, Vec<Notice>) {
        let now = Instant::now();
        if now < self.next_poll {
            return (Vec::new(), Vec::new());
        }
        self.next_poll = now + self.interval;
        let now_ms = now.duration_since(self.epoch).as_millis() as u64;
        if let Some(sim) = &self.sim {
            sim.advance((now_ms - self.sim_ms) as u32);
            self.sim_ms = now_ms;
        }
        let poll = self.link.poll(now_ms);
        (poll.commands, poll.notices)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kiosk::api::ErrorCause;

    fn states() -> Vec<State> {
        vec![
            State::Attract,
            State::Consent,
            State::LivePreview { guide: None },
            State::Countdown { seconds_left: 2 },
            State::Capture,
            State::Processing { stage: crate::kiosk::api::ProcessingStage::BodyFit, progress: 0.42, eta_ms: 0 },
            State::Preview { glb_bytes: 1 },
            State::Export,
            State::Done { file: "f".into(), safe_to_remove: true },
            State::Error { cause: ErrorCause::StickFull, message: "m".into() },
        ]
    }

    #[test]
    fn the_ring_shows_each_daemon_state() {
        use BoothState::*;
        let shown: Vec<BoothState> = states().iter().map(|s| light_for(s).state).collect();
        assert_eq!(shown, [Ready, Ready, Ready, Countdown, HoldStill, Working, Done, Working, Done, Error]);
        assert_eq!(light_for(&states()[5]), Light::working(42));
        assert_eq!(light_for(&states()[3]), Light::countdown(2));
    }

    #[test]
    fn no_button_gives_consent_and_each_command_means_what_the_api_would() {
        for command in [BoothCommand::Start, BoothCommand::Capture, BoothCommand::Export] {
            assert!(events_for(command, &State::Consent).is_empty(), "{command:?} in consent");
        }
        let s = states();
        assert_eq!(events_for(BoothCommand::Start, &s[0]), [Event::Start]);
        assert_eq!(events_for(BoothCommand::Start, &s[2]), [Event::Capture]);
        assert_eq!(events_for(BoothCommand::Capture, &s[3]), [Event::Capture]);
        assert_eq!(events_for(BoothCommand::Start, &s[6]), [Event::Export]);
        assert_eq!(events_for(BoothCommand::Start, &s[8]), [Event::Dismiss, Event::Start]);
        assert_eq!(events_for(BoothCommand::Start, &s[9]), [Event::Dismiss]);
        // While the booth works, buttons do nothing.
        for busy in [&s[4], &s[5], &s[7]] {
            for command in [BoothCommand::Start, BoothCommand::Capture, BoothCommand::Export] {
                assert!(events_for(command, busy).is_empty(), "{command:?} in {busy:?}");
            }
        }
    }
}
