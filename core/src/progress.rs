//! How far a reconstruction is, for whoever shows it (the booth's screen, a terminal): each stage tells a
//! [`Progress`] its name and how far through it is, from the thread it runs on, as often as once a step.

/// The stages of [`crate::pipeline::reconstruct`], in the order they run.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Mask, landmarks, the body fitted to them, the photo projected (the body prior).
    BodyFit,
    /// TeCH 3.3: the clothed shape.
    Geometry,
    /// TeCH 3.4: the colours.
    Texture,
}

/// Told `(stage, fraction of that stage done, 0 to 1)`; it must be cheap (a channel send, a throttle).
pub type Progress<'a> = &'a (dyn Fn(Stage, f32) + Sync);

/// Reports to `progress` when there is one.
pub fn report(progress: Option<Progress>, stage: Stage, fraction: f32) {
    if let Some(p) = progress {
        p(stage, fraction.clamp(0.0, 1.0));
    }
}
