//! The visit as one state machine: [`State`] (shared with the UI through the API schema), [`Event`], and every
//! transition in [`transition`]. The function is pure: the daemon carries out the [`Effect`]s it returns, in
//! order, and journals the new state before anyone is told about it.

pub use super::api::{ErrorCause, PoseGuide, ProcessingStage, State};
use std::time::Duration;

#[derive(Clone, Debug, PartialEq)]
pub enum Event {
    // The guest's commands (through the API).
    Start,
    Consent,
    Decline,
    Capture,
    Retake,
    Export,
    Delete,
    Dismiss,
    /// The current state's timeout ran out (walk-away, countdown tick, attract housekeeping).
    Timeout,
    // From the booth's worker.
    PoseGuide(PoseGuide),
    Captured,
    CameraLost(String),
    CameraBack,
    Progress {
        stage: ProcessingStage,
        progress: f32,
        eta_ms: u64,
    },
    Reconstructed {
        glb_bytes: u64,
    },
    ReconstructionFailed(String),
    Exported {
        file: String,
        safe_to_remove: bool,
    },
    ExportFailed {
        cause: ErrorCause,
        message: String,
    },
}

/// How a visit ended, as the journal records it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Outcome {
    Exported,
    Deleted,
    Declined,
    WalkedAway,
    Failed,
    /// The daemon stopped (crash, power cut) and the visit could not be offered again.
    Interrupted,
}

impl Outcome {
    pub fn name(self) -> &'static str {
        match self {
            Outcome::Exported => "exported",
            Outcome::Deleted => "deleted",
            Outcome::Declined => "declined",
            Outcome::WalkedAway => "walked_away",
            Outcome::Failed => "failed",
            Outcome::Interrupted => "interrupted",
        }
    }
}

#[derive(Clone, Debug, PartialEq)]
pub enum Effect {
    /// A new visit: a journal row and a spool folder.
    OpenSession,
    /// Look at camera frames for the pose guide until the state changes.
    StartPreview,
    /// Clean plate and photo into the spool.
    Capture,
    Reconstruct,
    Export,
    /// Drop the photo and intermediate files of the visit (a retake keeps the visit).
    DiscardCapture,
    /// End the visit: journal outcome, spool purged.
    CloseSession(Outcome),
    /// Attract's housekeeping: spool folders past their retention are purged.
    PurgeExpired,
    /// Count a retake.
    CountRetake,
}

/// The per-state timeouts (from the config).
#[derive(Clone, Debug, PartialEq)]
pub struct Timeouts {
    pub consent: Duration,
    pub live_preview: Duration,
    pub countdown_step: Duration,
    pub capture: Duration,
    pub processing: Duration,
    pub preview: Duration,
    pub export: Duration,
    pub done: Duration,
    pub error: Duration,
    /// How often attract purges expired spool folders and the camera-lost state probes the camera.
    pub housekeeping: Duration,
}

/// How long a state may last before [`Event::Timeout`]. Every state has one.
pub fn timeout(state: &State, t: &Timeouts) -> Duration {
    match state {
        State::Attract => t.housekeeping,
        State::Consent => t.consent,
        State::LivePreview { .. } => t.live_preview,
        State::Countdown { .. } => t.countdown_step,
        State::Capture => t.capture,
        State::Processing { .. } => t.processing,
        State::Preview { .. } => t.preview,
        State::Export => t.export,
        State::Done { .. } => t.done,
        State::Error { cause: ErrorCause::CameraLost, .. } => t.housekeeping,
        State::Error { .. } => t.error,
    }
}

pub struct Transition {
    pub next: State,
    pub effects: Vec<Effect>,
}

fn to(next: State, effects: Vec<Effect>) -> Option<Transition> {
    Some(Transition { next, effects })
}

fn live() -> State {
    State::LivePreview { guide: None }
}

/// Every transition of the booth. None: the event means nothing in this state (a command is rejected, a late
/// worker result is dropped).
pub fn transition(state: &State, event: &Event, countdown_seconds: u32) -> Option<Transition> {
    use Effect::*;
    use Event as E;
    use State as S;
    let attract = |outcome| to(S::Attract, vec![CloseSession(outcome)]);
    let camera_lost = |message: &String| {
        to(S::Error { cause: ErrorCause::CameraLost, message: message.clone() }, vec![CloseSession(Outcome::Failed)])
    };
    match (state, event) {
        (S::Attract, E::Start) => to(S::Consent, vec![OpenSession]),
        (S::Attract, E::Timeout) => to(S::Attract, vec![PurgeExpired]),

        (S::Consent, E::Consent) => to(live(), vec![StartPreview]),
        (S::Consent, E::Decline) => attract(Outcome::Declined),
        (S::Consent, E::Timeout) => attract(Outcome::WalkedAway),

        (S::LivePreview { .. }, E::PoseGuide(g)) => to(S::LivePreview { guide: Some(*g) }, vec![]),
        (S::LivePreview { .. }, E::Capture) => to(S::Countdown { seconds_left: countdown_seconds.max(1) }, vec![]),
        (S::LivePreview { .. } | S::Countdown { .. }, E::Delete) => attract(Outcome::Deleted),
        (S::LivePreview { .. } | S::Countdown { .. } | S::Capture, E::CameraLost(m)) => camera_lost(m),
        (S::LivePreview { .. }, E::Timeout) => attract(Outcome::WalkedAway),

        (S::Countdown { seconds_left }, E::Timeout) if *seconds_left > 1 => {
            to(S::Countdown { seconds_left: seconds_left - 1 }, vec![])
        }
        (S::Countdown { .. }, E::Timeout) => to(S::Capture, vec![Capture]),
        // Capture during the countdown (the controller's button): the photo now, the rest of the countdown skipped.
        (S::Countdown { .. }, E::Capture) => to(S::Capture, vec![Capture]),

        (S::Capture, E::Captured) => {
            to(S::Processing { stage: ProcessingStage::Starting, progress: 0.0, eta_ms: 0 }, vec![Reconstruct])
        }
        (S::Capture, E::Timeout) => camera_lost(&"the camera gave no photo in time".to_string()),

        (S::Processing { .. }, E::Progress { stage, progress, eta_ms }) => {
            to(S::Processing { stage: *stage, progress: *progress, eta_ms: *eta_ms }, vec![])
        }
        (S::Processing { .. }, E::Reconstructed { glb_bytes }) => to(S::Preview { glb_bytes: *glb_bytes }, vec![]),
        (S::Processing { .. }, E::ReconstructionFailed(m)) => {
            to(S::Error { cause: ErrorCause::ReconstructionFailed, message: m.clone() }, vec![DiscardCapture])
        }
        (S::Processing { .. }, E::Timeout) => to(
            S::Error { cause: ErrorCause::ReconstructionFailed, message: "the reconstruction took too long".into() },
            vec![DiscardCapture],
        ),

        (S::Preview { .. }, E::Export) => to(S::Export, vec![Export]),
        (S::Preview { .. } | S::Error { cause: ErrorCause::ReconstructionFailed, .. }, E::Retake) => {
            to(live(), vec![DiscardCapture, CountRetake, StartPreview])
        }
        (S::Preview { .. }, E::Delete) => attract(Outcome::Deleted),
        (S::Preview { .. }, E::Timeout) => attract(Outcome::WalkedAway),

        (S::Export, E::Exported { file, safe_to_remove }) => {
            to(S::Done { file: file.clone(), safe_to_remove: *safe_to_remove }, vec![CloseSession(Outcome::Exported)])
        }
        (S::Export, E::ExportFailed { cause, message }) => {
            to(S::Error { cause: *cause, message: message.clone() }, vec![])
        }
        (S::Export, E::Timeout) => {
            to(S::Error { cause: ErrorCause::StickPulled, message: "the stick did not answer in time".into() }, vec![])
        }

        // The visit is already closed (exported) when Done is entered.
        (S::Done { .. }, E::Timeout | E::Dismiss | E::Start) => to(S::Attract, vec![]),

        (S::Error { cause: ErrorCause::CameraLost, .. }, E::CameraBack) => to(S::Attract, vec![]),
        (S::Error { cause: ErrorCause::ReconstructionFailed, .. }, E::Delete | E::Dismiss) => attract(Outcome::Failed),
        (S::Error { cause: ErrorCause::ReconstructionFailed, .. }, E::Timeout) => attract(Outcome::WalkedAway),
        // A stick error keeps the avatar in the spool: retry (after plugging a stick in) or give up.
        (
            S::Error { cause: ErrorCause::NoStick | ErrorCause::StickFull | ErrorCause::StickPulled, .. },
            E::Export | E::Dismiss,
        ) => to(S::Export, vec![Export]),
        (S::Error { cause: ErrorCause::NoStick | ErrorCause::StickFull | ErrorCause::StickPulled, .. }, E::Delete) => {
            attract(Outcome::Deleted)
        }
        (S::Error { cause: ErrorCause::NoStick | ErrorCause::StickFull | ErrorCause::StickPulled, .. }, E::Timeout) => {
            attract(Outcome::WalkedAway)
        }
        _ => None,
    }
}

/// Whether a state belongs to an open visit (the guest's data is in the spool).
pub fn in_session(state: &State) -> bool {
    !matches!(state, State::Attract | State::Done { .. } | State::Error { cause: ErrorCause::CameraLost, .. })
}
