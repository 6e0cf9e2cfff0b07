//! The booth's screens. [`BoothUi`] holds what the daemon last said (its state, the live view's frame) and what
//! only the screen knows (a confirmation open, the avatar's turn, the last touch); [`BoothUi::ui`] draws the
//! screen of the current state and turns the guest's taps into API commands. Everything is drawn from the
//! screen's size, so the same code serves 1080x1920 portrait and 1920x1080 landscape; every touch target is at
//! least [`MIN_TARGET_MM`] at the configured DPI.

use crate::avatar::{AvatarModel, View};
use crate::client::{Client, Event, Frame};
use crate::config::UiConfig;
use crate::strings::{Lang, Text, fill, text};
use eframe::egui::{
    self, Align2, Color32, ColorImage, CornerRadius, FontId, Pos2, Rect, Role, Sense, Stroke, TextureHandle,
    TextureOptions, Vec2, WidgetInfo, pos2, vec2,
};
use lifelike_api::{
    Body, Command, Distance, ErrorCause, OperatorStatus, PoseGuide, ProcessingStage, SKELETON_BONES, State,
};
use std::sync::Arc;
use std::sync::mpsc::Receiver;

/// The smallest touch target, millimetres on the glass.
pub const MIN_TARGET_MM: f32 = 15.0;

const BG: Color32 = Color32::from_rgb(20, 24, 31);
const PANEL: Color32 = Color32::from_rgb(34, 40, 51);
const INK: Color32 = Color32::from_rgb(242, 244, 247);
const MUTED: Color32 = Color32::from_rgb(160, 170, 186);
const GREEN: Color32 = Color32::from_rgb(46, 182, 125);
const AMBER: Color32 = Color32::from_rgb(242, 169, 59);
const RED: Color32 = Color32::from_rgb(229, 72, 77);
const BLUE: Color32 = Color32::from_rgb(64, 132, 246);

/// A screen-only layer over the daemon's state.
#[derive(Clone, Debug, PartialEq)]
pub enum Overlay {
    /// "Delete your photo and avatar?" before a Delete goes to the daemon.
    ConfirmDelete,
    /// The operator page: PIN entry until `unlocked`.
    Operator { pin: String, unlocked: bool, wrong: bool },
}

/// How often a touching guest tells the daemon they are still there.
const KEEP_ALIVE_EVERY_S: f64 = 5.0;

/// Which visit's file a screen wants ("preview": the spool's, "done": the stick's) and its loading state.
struct AvatarSlot {
    key: Option<(u64, &'static str)>,
    /// Asked the daemon for it and waiting.
    fetching: bool,
    loading: Option<Receiver<Result<AvatarModel, String>>>,
    model: Option<Arc<AvatarModel>>,
    error: Option<String>,
    texture: Option<TextureHandle>,
    /// What the texture shows, so an unchanged view is not drawn again.
    drawn: Option<(View, [u32; 2])>,
}

impl AvatarSlot {
    fn empty() -> AvatarSlot {
        AvatarSlot { key: None, fetching: false, loading: None, model: None, error: None, texture: None, drawn: None }
    }

    fn ready(model: Arc<AvatarModel>) -> AvatarSlot {
        AvatarSlot { model: Some(model), ..AvatarSlot::empty() }
    }

    /// Asks the daemon for the file of `key` (once per key).
    fn want(&mut self, key: (u64, &'static str), client: Option<&Client>) {
        if self.key == Some(key) {
            return;
        }
        *self = AvatarSlot { key: Some(key), ..AvatarSlot::empty() };
        self.fetching = client.is_some_and(Client::fetch_avatar);
    }

    /// The file arrived: read it on a thread (a few MB of glTF take a moment).
    fn arrived(&mut self, session: u64, bytes: Vec<u8>) {
        if self.key.map(|k| k.0) != Some(session) {
            return;
        }
        self.fetching = false;
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let _ = tx.send(AvatarModel::from_glb(&bytes));
        });
        self.loading = Some(rx);
    }

    fn failed(&mut self, reason: String) {
        self.fetching = false;
        self.error = Some(reason);
    }

    fn poll(&mut self) {
        if let Some(rx) = &self.loading
            && let Ok(r) = rx.try_recv()
        {
            match r {
                Ok(m) => self.model = Some(Arc::new(m)),
                Err(e) => self.error = Some(e),
            }
            self.loading = None;
        }
    }

    /// Loads synchronously (tests, benches).
    pub fn wait(&mut self) {
        if let Some(rx) = self.loading.take() {
            match rx.recv() {
                Ok(Ok(m)) => self.model = Some(Arc::new(m)),
                Ok(Err(e)) => self.error = Some(e),
                Err(_) => self.error = Some("the loader stopped".into()),
            }
        }
    }
}

pub struct BoothUi {
    pub cfg: UiConfig,
    pub lang: Lang,
    client: Option<Client>,
    /// Whether the daemon is connected (a UI without a client is a test's: connected when it has a state).
    pub connected: bool,
    pub state: Option<State>,
    pub session: Option<u64>,
    /// The daemon's time left in this state when it last said so.
    pub time_left_ms: Option<u64>,
    /// egui time when the state last changed; the last touch.
    state_since: Option<f64>,
    pub last_touch: Option<f64>,
    pub frame: Option<Frame>,
    frame_texture: Option<TextureHandle>,
    frame_dirty: bool,
    pub overlay: Option<Overlay>,
    /// The guest's avatar (spool or stick) and the attract loop's.
    avatar: AvatarSlot,
    attract: AvatarSlot,
    pub view: View,
    /// Preview: the clip name picked, and whether the guest turned the avatar by hand.
    pub clip: Option<&'static str>,
    corner_down_since: Option<f64>,
    pub status: Option<OperatorStatus>,
    status_asked: Option<f64>,
    /// Every command this UI sent (or would have sent, without a client), in order.
    pub sent: Vec<Command>,
    /// Fixed time for snapshots: animations drawn at this egui time.
    pub frozen_time: Option<f64>,
    /// How long the last avatar draw took (ms), for the bench.
    pub last_render_ms: f64,
    /// When a keep-alive last went to the daemon (egui time), and how many went.
    keep_alive_at: Option<f64>,
    pub keep_alives: u32,
    /// The daemon's reason for refusing the operator's last command.
    pub refused: Option<String>,
    /// Stop (false) or power off (true) pressed once on the operator page: a second press within a few seconds
    /// sends it.
    shutdown_armed: Option<(bool, f64)>,
    /// The 3D preview through the wgpu paint callback ([`crate::avatar_gpu::install`] was called on the render
    /// state); otherwise the CPU renderer's picture.
    pub gpu_preview: bool,
}

impl BoothUi {
    pub fn new(cfg: UiConfig, client: Option<Client>) -> BoothUi {
        BoothUi {
            lang: cfg.lang,
            cfg,
            client,
            connected: false,
            state: None,
            session: None,
            time_left_ms: None,
            state_since: None,
            last_touch: None,
            frame: None,
            frame_texture: None,
            frame_dirty: false,
            overlay: None,
            avatar: AvatarSlot::empty(),
            attract: AvatarSlot::empty(),
            view: View { yaw: 0.0, clip: None, time: 0.0 },
            clip: Some("idle"),
            corner_down_since: None,
            status: None,
            status_asked: None,
            sent: Vec::new(),
            frozen_time: None,
            last_render_ms: 0.0,
            keep_alive_at: None,
            keep_alives: 0,
            refused: None,
            shutdown_armed: None,
            gpu_preview: false,
        }
    }

    /// The attract loop's turning figure (and the preview's stand-in in tests).
    pub fn set_attract_model(&mut self, model: Arc<AvatarModel>) {
        self.attract = AvatarSlot::ready(model);
    }

    /// Shows this avatar as the guest's (tests, benches): as if the daemon had sent the state's file.
    pub fn set_guest_model(&mut self, model: Arc<AvatarModel>) {
        let key = self.avatar_key();
        self.avatar = AvatarSlot { key, ..AvatarSlot::ready(model) };
    }

    /// The daemon's state as a message would set it (tests set states directly).
    pub fn set_state(&mut self, session: Option<u64>, state: State, time_left_ms: Option<u64>) {
        let changed = self.state.as_ref().map(State::name) != Some(state.name());
        if changed {
            self.state_since = None;
            self.last_touch = None;
            if matches!(self.overlay, Some(Overlay::ConfirmDelete)) {
                self.overlay = None;
            }
            if !matches!(state, State::LivePreview { .. } | State::Countdown { .. } | State::Capture) {
                self.frame = None;
            }
            if matches!(state, State::Preview { .. }) {
                self.view = View { yaw: 0.0, clip: None, time: 0.0 };
                self.clip = Some("idle");
            }
            if matches!(state, State::Attract) {
                self.lang = self.cfg.lang;
            }
        }
        self.state = Some(state);
        self.session = session;
        self.time_left_ms = time_left_ms;
        self.connected = true;
        if let Some(k) = self.avatar_key() {
            self.avatar.want(k, self.client.as_ref());
        }
    }

    pub fn set_frame(&mut self, frame: Frame) {
        self.frame = Some(frame);
        self.frame_dirty = true;
    }

    /// Which file the current state shows: the preview's (the spool's copy) or done's (read back from the stick).
    fn avatar_key(&self) -> Option<(u64, &'static str)> {
        match (&self.state, self.session) {
            (Some(s @ (State::Preview { .. } | State::Done { .. })), Some(session)) => Some((session, s.name())),
            _ => None,
        }
    }

    /// Waits up to `limit` for the avatar of the current state to arrive and be read (tests).
    pub fn wait_for_avatar(&mut self, limit: std::time::Duration) -> Result<(), String> {
        let t = std::time::Instant::now();
        while self.avatar.fetching && t.elapsed() < limit {
            self.pump();
            std::thread::sleep(std::time::Duration::from_millis(10));
        }
        self.avatar.wait();
        match (&self.avatar.model, &self.avatar.error) {
            (Some(_), _) => Ok(()),
            (None, Some(e)) => Err(e.clone()),
            (None, None) if self.avatar.fetching => Err(format!("no avatar within {limit:?}")),
            (None, None) => Err("no avatar is wanted in this state".into()),
        }
    }

    pub fn avatar_model(&self) -> Option<&Arc<AvatarModel>> {
        self.avatar.model.as_ref()
    }

    fn handle(&mut self, e: Event) {
        match e {
            Event::Connected => self.connected = true,
            Event::Disconnected(_) => {
                // What the daemon said is void until a daemon says it again; a file not yet here is asked for
                // again then.
                self.connected = false;
                self.frame = None;
                self.state = None;
                if self.avatar.model.is_none() {
                    self.avatar = AvatarSlot::empty();
                }
            }
            Event::Frame(f) => self.set_frame(f),
            Event::Avatar { session, bytes } => self.avatar.arrived(session, bytes),
            Event::AvatarFailed(reason) => self.avatar.failed(reason),
            Event::Message(m) => match m.body {
                Body::State { session, state, time_left_ms } => self.set_state(session, state, time_left_ms),
                Body::Status { status, .. } => self.status = Some(status),
                Body::Rejected { reason, .. } => self.refused = Some(reason),
                _ => {}
            },
        }
    }

    /// A guest touching a screen that waits for them: the daemon's walk-away clock starts again (at most every
    /// few seconds), so turning the avatar for a long time never loses it.
    fn keep_alive(&mut self, now: f64) {
        let waiting = self.state.as_ref().is_some_and(State::waits_for_guest);
        if !waiting || self.keep_alive_at.is_some_and(|t| now - t < KEEP_ALIVE_EVERY_S) {
            return;
        }
        self.keep_alive_at = Some(now);
        self.keep_alives += 1;
        if let Some(c) = &self.client {
            c.send(Command::KeepAlive);
        }
    }

    /// Reads what the daemon sent since the last frame.
    pub fn pump(&mut self) {
        let events = self.client.as_ref().map(Client::poll).unwrap_or_default();
        for e in events {
            self.handle(e);
        }
        if let Some(c) = &self.client {
            self.connected = c.connected() && self.connected;
        }
        self.avatar.poll();
        self.attract.poll();
    }

    fn act(&mut self, command: Command) {
        if let Some(c) = &self.client {
            c.send(command.clone());
        }
        self.sent.push(command);
    }

    fn now(&self, ui: &egui::Ui) -> f64 {
        self.frozen_time.unwrap_or_else(|| ui.input(|i| i.time))
    }

    /// The whole screen.
    pub fn ui(&mut self, ui: &mut egui::Ui) {
        self.pump();
        let now = self.now(ui);
        let screen = ui.max_rect();
        let ppp = ui.ctx().pixels_per_point();
        let l = Layout::new(screen, self.cfg.points_per_mm(ppp));
        ui.painter().rect_filled(screen, 0.0, BG);
        let touched = ui.input(|i| i.pointer.any_pressed() || i.pointer.is_decidedly_dragging());
        if touched || self.last_touch.is_none() {
            self.last_touch = Some(now);
        }
        if touched {
            self.keep_alive(now);
        }
        if self.state_since.is_none() {
            self.state_since = Some(now);
        }
        let state = if self.connected { self.state.clone() } else { None };
        match &state {
            None => self.one_moment(ui, &l),
            Some(State::Attract) => self.attract_screen(ui, &l, now),
            Some(State::Consent) => self.consent(ui, &l),
            Some(State::LivePreview { guide }) => self.live(ui, &l, *guide, None),
            Some(State::Countdown { seconds_left }) => self.live(ui, &l, None, Some(*seconds_left)),
            Some(State::Capture) => self.capture(ui, &l),
            Some(State::Processing { stage, progress, eta_ms }) => {
                self.processing(ui, &l, *stage, *progress, *eta_ms, now)
            }
            Some(State::Preview { .. }) => self.preview(ui, &l, now),
            Some(State::Export) => self.export(ui, &l, now),
            Some(State::Done { file, safe_to_remove }) => self.done(ui, &l, file, *safe_to_remove, now),
            Some(State::Error { cause, .. }) => self.error(ui, &l, *cause),
        }
        if state.is_some() && !matches!(state, Some(State::Attract)) && self.overlay.is_none() {
            self.language_button(ui, &l);
        }
        if let Some(s) = &state {
            self.idle(ui, &l, s, now);
        }
        match self.overlay.clone() {
            Some(Overlay::ConfirmDelete) => self.confirm_delete(ui, &l),
            Some(Overlay::Operator { pin, unlocked, wrong }) => self.operator(ui, &l, pin, unlocked, wrong, now),
            None => {}
        }
        self.operator_corner(ui, &l, now);
        // Animations and the idle clock need frames even without input: 30 a second where the guest acts, 12 on
        // the screens nobody touches (attract's figure is drawn on the CPU, and processing shares it with the
        // reconstruction).
        if self.frozen_time.is_none() {
            let quiet = matches!(state, Some(State::Attract | State::Processing { .. }) | None);
            ui.ctx().request_repaint_after(std::time::Duration::from_millis(if quiet { 83 } else { 33 }));
        }
    }

    fn t(&self, t: Text) -> &'static str {
        text(self.lang, t)
    }

    // ---- screens -------------------------------------------------------------------------------------------

    fn one_moment(&mut self, ui: &mut egui::Ui, l: &Layout) {
        let p = ui.painter();
        let c = l.r.center();
        spinner(p, pos2(c.x, c.y - l.s * 0.12), l.s * 0.06, self.now(ui), BLUE);
        l.centred(p, pos2(c.x, c.y), self.t(Text::OneMoment), l.title(), INK);
        l.centred(p, pos2(c.x, c.y + l.title() * 1.6), self.t(Text::OneMomentDetail), l.body(), MUTED);
    }

    fn attract_screen(&mut self, ui: &mut egui::Ui, l: &Layout, now: f64) {
        let r = l.r;
        let (figure, words) = if l.portrait {
            (
                Rect::from_min_max(
                    pos2(r.left(), r.top() + r.height() * 0.22),
                    pos2(r.right(), r.bottom() - r.height() * 0.14),
                ),
                r,
            )
        } else {
            let split = r.left() + r.width() * 0.5;
            (
                Rect::from_min_max(r.left_top(), pos2(split, r.bottom())),
                Rect::from_min_max(pos2(split, r.top()), r.right_bottom()),
            )
        };
        let view = View { yaw: (now * 0.7) as f32, clip: None, time: 0.0 };
        if let Some(m) = self.attract.model.clone() {
            let rect = figure.shrink(l.s * 0.04);
            let gpu = self.gpu_preview;
            draw_avatar(
                ui,
                &mut self.attract,
                &m,
                view,
                rect,
                self.cfg.render_scale,
                BG,
                gpu,
                &mut self.last_render_ms,
            );
        }
        let p = ui.painter();
        let x = words.center().x;
        let mut y = if l.portrait { r.top() + r.height() * 0.07 } else { r.top() + r.height() * 0.30 };
        let wrap = words.width() * 0.85;
        y += l.wrapped_centred(p, pos2(x, y), self.t(Text::AttractTitle), l.title() * 1.25, INK, wrap);
        y += l.s * 0.03;
        y += l.wrapped_centred(p, pos2(x, y), self.t(Text::AttractSubtitle), l.body(), MUTED, wrap);
        let pulse = 0.75 + 0.25 * (now * 2.5).sin() as f32;
        let tap_y = if l.portrait { r.bottom() - r.height() * 0.08 } else { y + l.s * 0.12 };
        let tap = Rect::from_center_size(pos2(x, tap_y), vec2(wrap.min(l.s * 0.9), l.button_h()));
        p.rect_filled(tap, CornerRadius::same(255), GREEN.gamma_multiply(pulse));
        l.centred(p, tap.center(), self.t(Text::AttractTap), l.button(), Color32::BLACK);
        // The whole screen is the start button.
        let label = self.t(Text::AttractTap);
        let resp = ui.interact(r, ui.scope_id().with("attract"), Sense::click());
        resp.widget_info(|| WidgetInfo::labeled(Role::Button, true, label));
        if resp.clicked() {
            self.act(Command::Start);
        }
    }

    fn consent(&mut self, ui: &mut egui::Ui, l: &Layout) {
        let r = l.content();
        let p = ui.painter();
        let mut y = r.top();
        y += l.wrapped_left(p, pos2(r.left(), y), self.t(Text::ConsentTitle), l.title(), INK, r.width());
        y += l.s * 0.04;
        let items = [
            (Text::ConsentPhoto, BLUE),
            (Text::ConsentUse, BLUE),
            (Text::ConsentNothingLeaves, GREEN),
            (Text::ConsentDeleted, GREEN),
        ];
        for (t, c) in items {
            let dot = l.body() * 0.35;
            p.circle_filled(pos2(r.left() + dot, y + l.body() * 0.6), dot, c);
            y += l.wrapped_left(p, pos2(r.left() + dot * 4.0, y), self.t(t), l.body(), INK, r.width() - dot * 4.0);
            y += l.body() * 0.8;
        }
        let (accept, decline) = l.two_buttons(r);
        if l.button_at(ui, accept, self.t(Text::ConsentAccept), GREEN, true).clicked() {
            self.act(Command::Consent);
        }
        if l.button_at(ui, decline, self.t(Text::ConsentDecline), PANEL, true).clicked() {
            self.act(Command::Decline);
        }
    }

    /// The camera's view with the pose guide (live preview), or with the countdown over it.
    fn live(&mut self, ui: &mut egui::Ui, l: &Layout, guide: Option<PoseGuide>, countdown: Option<u32>) {
        let r = l.content();
        let (image_area, side) = if l.portrait {
            let h = (r.width() * 9.0 / 16.0).min(r.height() * 0.5);
            let top = r.top() + l.title() * 1.8;
            (
                Rect::from_min_size(pos2(r.left(), top), vec2(r.width(), h)),
                Rect::from_min_max(pos2(r.left(), top + h + l.s * 0.04), r.right_bottom()),
            )
        } else {
            let w = r.width() * 0.64;
            let top = r.top() + l.title() * 1.8;
            (
                Rect::from_min_max(pos2(r.left(), top), pos2(r.left() + w, r.bottom())),
                Rect::from_min_max(pos2(r.left() + w + l.s * 0.04, top), r.right_bottom()),
            )
        };
        let title = if countdown.is_some() { Text::CountdownHold } else { Text::LiveTitle };
        l.wrapped_left(ui.painter(), r.left_top(), self.t(title), l.title(), INK, r.width());
        // The camera image, letterboxed.
        let img = self.frame_rect(ui, image_area);
        let ready = guide.is_some_and(|g| g.ready());
        let p = ui.painter();
        if self.frame.is_none() {
            p.rect_filled(image_area, CornerRadius::same(12), PANEL);
        }
        let skeleton = guide.and_then(|g| g.skeleton).filter(|_| self.frame.is_some());
        // The target pose, faint once the guest's own skeleton is drawn over it.
        let target = if ready || countdown.is_some() { GREEN } else { INK };
        pose_guide(p, img, if skeleton.is_some() { target.gamma_multiply(0.35) } else { target });
        if let Some(points) = skeleton {
            guest_skeleton(p, img, &points, if ready || countdown.is_some() { GREEN } else { AMBER });
        }
        if let Some(n) = countdown {
            // Big enough to read from where the guest stands: the whole free side of the screen.
            p.rect_filled(img, 0.0, Color32::from_black_alpha(110));
            let size = (side.height() * 0.8).min(side.width() * 0.9);
            p.text(side.center(), Align2::CENTER_CENTER, n.to_string(), FontId::proportional(size), GREEN);
            return;
        }
        // The one thing to do now, big; the checklist under it.
        let hint = match guide {
            None => (Text::LiveLooking, MUTED),
            Some(g) if !g.person_found => (Text::LiveStepIn, AMBER),
            Some(g) if !g.feet_in_frame => (Text::LiveFeet, AMBER),
            Some(g) if g.distance == Distance::TooClose => (Text::LiveTooClose, AMBER),
            Some(g) if g.distance == Distance::TooFar => (Text::LiveTooFar, AMBER),
            Some(g) if !g.arms_in_a_pose => (Text::LiveArms, AMBER),
            Some(_) => (Text::LiveReady, GREEN),
        };
        let mut y = side.top();
        y += l.wrapped_left(p, pos2(side.left(), y), self.t(hint.0), l.body() * 1.2, hint.1, side.width());
        y += l.s * 0.025;
        if let Some(g) = guide {
            let checks = [
                (Text::CheckPerson, g.person_found),
                (Text::CheckFeet, g.feet_in_frame),
                (Text::CheckArms, g.arms_in_a_pose),
                (Text::CheckDistance, g.distance == Distance::Good),
            ];
            for (t, ok) in checks {
                let s = l.small();
                tick(p, pos2(side.left() + s * 0.5, y + s * 0.6), s * 0.5, ok);
                y += l.wrapped_left(
                    p,
                    pos2(side.left() + s * 1.6, y),
                    self.t(t),
                    s,
                    if ok { MUTED } else { INK },
                    side.width() - s * 1.6,
                );
                y += s * 0.35;
            }
        }
        let (take, cancel) = l.two_buttons(side);
        if l.button_at(ui, take, self.t(Text::LiveTakePhoto), if ready { GREEN } else { BLUE }, true).clicked() {
            self.act(Command::Capture);
        }
        if l.button_at(ui, cancel, self.t(Text::LiveCancel), PANEL, true).clicked() {
            self.overlay = Some(Overlay::ConfirmDelete);
        }
    }

    /// The preview frame's texture, drawn letterboxed into `area`; returns the image's rectangle.
    fn frame_rect(&mut self, ui: &mut egui::Ui, area: Rect) -> Rect {
        let Some(f) = &self.frame else {
            return Rect::from_center_size(area.center(), fit(vec2(16.0, 9.0), area.size()));
        };
        let image = ColorImage::from_rgb([f.width as usize, f.height as usize], &f.rgb);
        match &mut self.frame_texture {
            Some(t) if self.frame_dirty => t.set(image, TextureOptions::LINEAR),
            Some(_) => {}
            None => self.frame_texture = Some(ui.ctx().load_texture("live", image, TextureOptions::LINEAR)),
        }
        self.frame_dirty = false;
        let rect = Rect::from_center_size(area.center(), fit(vec2(f.width as f32, f.height as f32), area.size()));
        if let Some(t) = &self.frame_texture {
            ui.painter().image(t.id(), rect, Rect::from_min_max(Pos2::ZERO, pos2(1.0, 1.0)), Color32::WHITE);
        }
        rect
    }

    fn capture(&mut self, ui: &mut egui::Ui, l: &Layout) {
        let p = ui.painter();
        p.rect_filled(l.r, 0.0, Color32::from_gray(235));
        l.centred(p, l.r.center(), self.t(Text::CaptureSmile), l.title() * 2.0, Color32::BLACK);
    }

    fn processing(
        &mut self,
        ui: &mut egui::Ui,
        l: &Layout,
        stage: ProcessingStage,
        progress: f32,
        eta_ms: u64,
        now: f64,
    ) {
        let r = l.content();
        let p = ui.painter();
        let x = r.center().x;
        let mut y = r.top() + r.height() * 0.1;
        y += l.wrapped_centred(p, pos2(x, y), self.t(Text::ProcessingTitle), l.title(), INK, r.width());
        y += l.s * 0.02;
        let stage_text = self.t(match stage {
            ProcessingStage::Starting => Text::ProcessingStageStarting,
            ProcessingStage::BodyFit => Text::ProcessingStageFit,
            ProcessingStage::Geometry => Text::ProcessingStageClothed,
            ProcessingStage::Texture => Text::ProcessingStageColours,
            ProcessingStage::Encode => Text::ProcessingStageEncode,
        });
        y += l.wrapped_centred(p, pos2(x, y), stage_text, l.body(), MUTED, r.width());
        y += l.s * 0.05;
        // Something to look at: a ring of dots chasing each other (cheap: the reconstruction needs the CPU).
        let ring_r = if l.portrait { l.s * 0.12 } else { l.s * 0.07 };
        let centre = pos2(x, y + ring_r);
        for k in 0..12 {
            let a = k as f32 / 12.0 * std::f32::consts::TAU + (now * 2.0) as f32;
            let phase = ((k as f64 / 12.0 + now * 0.5).fract()) as f32;
            p.circle_filled(
                centre + ring_r * vec2(a.cos(), a.sin()),
                l.s * 0.012 * (0.6 + phase),
                BLUE.gamma_multiply(0.4 + 0.6 * phase),
            );
        }
        y += 2.0 * ring_r + l.s * 0.06;
        let bar = Rect::from_min_size(pos2(r.left(), y), vec2(r.width(), l.s * 0.035));
        p.rect_filled(bar, CornerRadius::same(255), PANEL);
        let f = progress.clamp(0.0, 1.0);
        if f > 0.0 {
            let mut done = bar;
            done.set_width((bar.width() * f).max(bar.height()));
            p.rect_filled(done, CornerRadius::same(255), GREEN);
        }
        y += bar.height() + l.s * 0.025;
        let eta = if eta_ms >= 1500 {
            fill(self.t(Text::ProcessingEta), &[&(eta_ms.div_ceil(1000)).to_string()])
        } else if f >= 0.85 {
            self.t(Text::ProcessingAlmost).to_string()
        } else {
            String::new()
        };
        if !eta.is_empty() {
            y += l.wrapped_centred(p, pos2(x, y), &eta, l.body(), INK, r.width());
        }
        y += l.s * 0.06;
        let tips = [Text::ProcessingTip1, Text::ProcessingTip2, Text::ProcessingTip3];
        let tip = tips[((now / 7.0) as usize) % tips.len()];
        let card_h = l.s * if l.portrait { 0.2 } else { 0.14 };
        let card = Rect::from_min_size(pos2(r.left(), y.min(r.bottom() - card_h)), vec2(r.width(), card_h));
        p.rect_filled(card, CornerRadius::same(16), PANEL);
        l.wrapped_centred(p, pos2(x, card.top() + l.s * 0.03), self.t(tip), l.body(), INK, card.width() * 0.9);
    }

    fn preview(&mut self, ui: &mut egui::Ui, l: &Layout, now: f64) {
        let r = l.content();
        l.wrapped_left(ui.painter(), r.left_top(), self.t(Text::PreviewTitle), l.title(), INK, r.width());
        let top = r.top() + l.title() * 1.6;
        let (stage, controls) = if l.portrait {
            let h = r.height() * 0.58;
            (
                Rect::from_min_size(pos2(r.left(), top), vec2(r.width(), h)),
                Rect::from_min_max(pos2(r.left(), top + h + l.s * 0.03), r.right_bottom()),
            )
        } else {
            let w = r.width() * 0.55;
            (
                Rect::from_min_max(pos2(r.left(), top), pos2(r.left() + w, r.bottom())),
                Rect::from_min_max(pos2(r.left() + w + l.s * 0.04, top), r.right_bottom()),
            )
        };
        ui.painter().rect_filled(stage, CornerRadius::same(16), PANEL);
        // Drag to turn; the clip plays in real time.
        let drag = ui.interact(stage, ui.scope_id().with("turn"), Sense::drag());
        let label = self.t(Text::PreviewDrag);
        drag.widget_info(|| WidgetInfo::labeled(Role::Image, true, label));
        self.view.yaw += drag.drag_delta().x * 0.012;
        let model = self.avatar.model.clone();
        if let Some(m) = &model {
            self.view.clip = self.clip.and_then(|c| m.clip_index(c));
            self.view.time = now as f32;
            let v = self.view;
            draw_avatar(
                ui,
                &mut self.avatar,
                m,
                v,
                stage.shrink(8.0),
                self.cfg.render_scale,
                PANEL,
                self.gpu_preview,
                &mut self.last_render_ms,
            );
        } else {
            let msg = if self.avatar.error.is_some() { "…" } else { self.t(Text::PreviewLoading) };
            l.centred(ui.painter(), stage.center(), msg, l.body(), MUTED);
        }
        l.centred(ui.painter(), pos2(stage.center().x, stage.bottom() - l.small()), label, l.small(), MUTED);
        // Controls: clips, front/back, then the three ways on.
        let gap = l.s * 0.02;
        let row_h = l.button_h();
        let mut y = controls.top();
        let clips = [("idle", Text::ClipIdle), ("wave", Text::ClipWave), ("walk", Text::ClipWalk)];
        let w3 = (controls.width() - 2.0 * gap) / 3.0;
        for (k, (name, t)) in clips.into_iter().enumerate() {
            let rect = Rect::from_min_size(pos2(controls.left() + k as f32 * (w3 + gap), y), vec2(w3, row_h));
            let on = self.clip == Some(name);
            if l.button_at(ui, rect, self.t(t), if on { BLUE } else { PANEL }, true).clicked() {
                self.clip = Some(name);
            }
        }
        y += row_h + gap;
        let w2 = (controls.width() - gap) / 2.0;
        let front = Rect::from_min_size(pos2(controls.left(), y), vec2(w2, row_h));
        let back = Rect::from_min_size(pos2(controls.left() + w2 + gap, y), vec2(w2, row_h));
        let facing_back = self.view.yaw.rem_euclid(std::f32::consts::TAU).sin().abs() < 0.7
            && self.view.yaw.rem_euclid(std::f32::consts::TAU).cos() < 0.0;
        if l.button_at(ui, front, self.t(Text::ViewFront), if facing_back { PANEL } else { BLUE }, true).clicked() {
            self.view.yaw = 0.0;
        }
        if l.button_at(ui, back, self.t(Text::ViewBack), if facing_back { BLUE } else { PANEL }, true).clicked() {
            self.view.yaw = std::f32::consts::PI;
        }
        let bottom = controls.bottom();
        let save = Rect::from_min_max(
            pos2(controls.left(), bottom - 2.0 * row_h - gap),
            pos2(controls.right(), bottom - row_h - gap),
        );
        let retake = Rect::from_min_size(pos2(controls.left(), bottom - row_h), vec2(w2, row_h));
        let delete = Rect::from_min_size(pos2(controls.left() + w2 + gap, bottom - row_h), vec2(w2, row_h));
        if l.button_at(ui, save, self.t(Text::PreviewSave), GREEN, true).clicked() {
            self.act(Command::Export);
        }
        if l.button_at(ui, retake, self.t(Text::PreviewRetake), PANEL, true).clicked() {
            self.act(Command::Retake);
        }
        if l.button_at(ui, delete, self.t(Text::PreviewDelete), PANEL, true).clicked() {
            self.overlay = Some(Overlay::ConfirmDelete);
        }
    }

    fn export(&mut self, ui: &mut egui::Ui, l: &Layout, now: f64) {
        let p = ui.painter();
        let c = l.r.center();
        stick_icon(p, pos2(c.x, c.y - l.s * 0.22), l.s * 0.12, BLUE);
        spinner(p, pos2(c.x, c.y - l.s * 0.04), l.s * 0.035, now, INK);
        let w = l.content().width();
        let mut y = c.y + l.s * 0.05;
        y += l.wrapped_centred(p, pos2(c.x, y), self.t(Text::ExportTitle), l.title(), INK, w);
        y += l.s * 0.02;
        y += l.wrapped_centred(p, pos2(c.x, y), self.t(Text::ExportWriting), l.body(), MUTED, w);
        y += l.s * 0.03;
        l.wrapped_centred(p, pos2(c.x, y), self.t(Text::ExportDontPull), l.body(), AMBER, w);
    }

    fn done(&mut self, ui: &mut egui::Ui, l: &Layout, file: &str, safe: bool, now: f64) {
        let r = l.content();
        let x = r.center().x;
        let p = ui.painter();
        let mut y = r.top() + r.height() * 0.04;
        let tick_r = l.s * 0.07;
        p.circle_filled(pos2(x, y + tick_r), tick_r, GREEN);
        tick_in(p, pos2(x, y + tick_r), tick_r * 0.6, true, INK);
        y += 2.0 * tick_r + l.s * 0.03;
        y += l.wrapped_centred(p, pos2(x, y), self.t(Text::DoneTitle), l.title(), INK, r.width());
        y += l.s * 0.015;
        y += l.wrapped_centred(p, pos2(x, y), &fill(self.t(Text::DoneFile), &[file]), l.small(), MUTED, r.width());
        y += l.s * 0.03;
        let (t, c) = if safe { (Text::DoneTakeStick, GREEN) } else { (Text::DoneWaitStick, AMBER) };
        y += l.wrapped_centred(p, pos2(x, y), self.t(t), l.body() * 1.15, c, r.width());
        y += l.s * 0.03;
        // The file as it is on the stick, read back and turning.
        let finish = Rect::from_min_max(pos2(r.left(), r.bottom() - l.button_h()), r.right_bottom());
        let stage = Rect::from_min_max(pos2(r.left(), y), pos2(r.right(), finish.top() - l.s * 0.03));
        if let Some(m) = self.avatar.model.clone()
            && stage.height() > l.s * 0.15
        {
            let v = View { yaw: (now * 0.8) as f32, clip: self.clip.and_then(|c| m.clip_index(c)), time: now as f32 };
            let gpu = self.gpu_preview;
            draw_avatar(ui, &mut self.avatar, &m, v, stage, self.cfg.render_scale, BG, gpu, &mut self.last_render_ms);
        }
        if l.button_at(ui, finish, self.t(Text::DoneFinish), GREEN, true).clicked() {
            self.act(Command::Dismiss);
        }
    }

    fn error(&mut self, ui: &mut egui::Ui, l: &Layout, cause: ErrorCause) {
        let r = l.content();
        let x = r.center().x;
        let (title, way, colour) = match cause {
            ErrorCause::CameraLost => (Text::ErrorCameraTitle, Text::ErrorCameraWay, RED),
            ErrorCause::NoStick => (Text::ErrorNoStickTitle, Text::ErrorNoStickWay, AMBER),
            ErrorCause::StickFull => (Text::ErrorStickFullTitle, Text::ErrorStickFullWay, AMBER),
            ErrorCause::StickPulled => (Text::ErrorStickPulledTitle, Text::ErrorStickPulledWay, AMBER),
            ErrorCause::ReconstructionFailed => (Text::ErrorReconTitle, Text::ErrorReconWay, AMBER),
        };
        let p = ui.painter();
        let mut y = r.top() + r.height() * 0.12;
        let ir = l.s * 0.08;
        match cause {
            ErrorCause::NoStick | ErrorCause::StickFull | ErrorCause::StickPulled => {
                stick_icon(p, pos2(x, y + ir), ir * 1.4, colour)
            }
            _ => {
                p.circle_filled(pos2(x, y + ir), ir, colour);
                p.text(pos2(x, y + ir), Align2::CENTER_CENTER, "!", FontId::proportional(ir * 1.5), BG);
            }
        }
        y += 2.0 * ir + l.s * 0.05;
        y += l.wrapped_centred(p, pos2(x, y), self.t(title), l.title(), INK, r.width());
        y += l.s * 0.03;
        l.wrapped_centred(p, pos2(x, y), self.t(way), l.body(), MUTED, r.width());
        let (first, second) = l.two_buttons(r);
        match cause {
            ErrorCause::CameraLost => {}
            ErrorCause::NoStick | ErrorCause::StickFull | ErrorCause::StickPulled => {
                if l.button_at(ui, first, self.t(Text::TryAgain), GREEN, true).clicked() {
                    self.act(Command::Export);
                }
                if l.button_at(ui, second, self.t(Text::PreviewDelete), PANEL, true).clicked() {
                    self.overlay = Some(Overlay::ConfirmDelete);
                }
            }
            ErrorCause::ReconstructionFailed => {
                if l.button_at(ui, first, self.t(Text::ErrorRetake), GREEN, true).clicked() {
                    self.act(Command::Retake);
                }
                if l.button_at(ui, second, self.t(Text::ErrorGiveUp), PANEL, true).clicked() {
                    self.act(Command::Delete);
                }
            }
        }
    }

    // ---- overlays and corners ------------------------------------------------------------------------------

    fn dim(&self, ui: &mut egui::Ui, l: &Layout, label: &str) -> Rect {
        // Swallows taps outside the card.
        let scrim = ui.interact(l.r, ui.scope_id().with("scrim"), Sense::click());
        scrim.widget_info(|| WidgetInfo::labeled(Role::Pane, true, label));
        ui.painter().rect_filled(l.r, 0.0, Color32::from_black_alpha(190));
        let w = if l.portrait { l.r.width() * 0.88 } else { l.r.width() * 0.55 };
        let h = if l.portrait { l.r.height() * 0.42 } else { l.r.height() * 0.62 };
        let card = Rect::from_center_size(l.r.center(), vec2(w, h));
        ui.painter().rect_filled(card, CornerRadius::same(24), PANEL);
        card.shrink(l.s * 0.04)
    }

    fn confirm_delete(&mut self, ui: &mut egui::Ui, l: &Layout) {
        let card = self.dim(ui, l, self.t(Text::DeleteConfirmTitle));
        let p = ui.painter();
        let x = card.center().x;
        let mut y = card.top();
        y += l.wrapped_centred(p, pos2(x, y), self.t(Text::DeleteConfirmTitle), l.title() * 0.85, INK, card.width());
        y += l.s * 0.02;
        l.wrapped_centred(p, pos2(x, y), self.t(Text::DeleteConfirmBody), l.body(), MUTED, card.width());
        let (yes, no) = l.two_buttons(card);
        if l.button_at(ui, yes, self.t(Text::DeleteConfirmYes), RED, true).clicked() {
            self.overlay = None;
            self.act(Command::Delete);
        }
        if l.button_at(ui, no, self.t(Text::DeleteConfirmNo), BG, true).clicked() {
            self.overlay = None;
        }
    }

    /// What leaving the current state after an idle timeout means (None: the guest is waiting on the booth).
    fn idle_command(state: &State) -> Option<Command> {
        match state {
            State::Consent => Some(Command::Decline),
            State::LivePreview { .. } | State::Preview { .. } => Some(Command::Delete),
            State::Error { cause: ErrorCause::CameraLost, .. } => None,
            State::Error { .. } => Some(Command::Delete),
            State::Done { .. } => Some(Command::Dismiss),
            _ => None,
        }
    }

    fn idle(&mut self, ui: &mut egui::Ui, l: &Layout, state: &State, now: f64) {
        let Some(command) = Self::idle_command(state) else { return };
        if matches!(self.overlay, Some(Overlay::Operator { .. })) {
            return;
        }
        let idle = now - self.last_touch.unwrap_or(now);
        let timeout = self.cfg.idle_timeout.as_secs_f64();
        let warn = self.cfg.idle_warning.as_secs_f64();
        if idle >= timeout {
            self.last_touch = Some(now);
            self.overlay = None;
            self.act(command);
            return;
        }
        // Done leaves quietly: the visit is already saved.
        if idle < timeout - warn || matches!(state, State::Done { .. }) {
            return;
        }
        let card = self.dim(ui, l, self.t(Text::IdleTitle));
        let p = ui.painter();
        let x = card.center().x;
        let mut y = card.top();
        y += l.wrapped_centred(p, pos2(x, y), self.t(Text::IdleTitle), l.title(), INK, card.width());
        y += l.s * 0.02;
        let left = ((timeout - idle).ceil() as u64).to_string();
        l.wrapped_centred(p, pos2(x, y), &fill(self.t(Text::IdleBody), &[&left]), l.body(), MUTED, card.width());
        let button = Rect::from_min_max(pos2(card.left(), card.bottom() - l.button_h()), card.right_bottom());
        // Any touch counts (it already reset the clock); the button says so.
        let _ = l.button_at(ui, button, self.t(Text::IdleContinue), GREEN, true);
    }

    fn language_button(&mut self, ui: &mut egui::Ui, l: &Layout) {
        let size = vec2(l.target() * 2.4, l.target());
        let rect =
            Rect::from_min_size(pos2(l.r.right() - size.x - l.margin() * 0.5, l.r.top() + l.margin() * 0.3), size);
        if l.button_at(ui, rect, self.t(Text::LanguageButton), PANEL, true).clicked() {
            self.lang = self.lang.next();
        }
    }

    /// A long press on the top-left corner opens the operator page.
    fn operator_corner(&mut self, ui: &mut egui::Ui, l: &Layout, now: f64) {
        if self.overlay.is_some() {
            return;
        }
        let corner = Rect::from_min_size(l.r.left_top(), Vec2::splat(l.target() * 1.3));
        let down =
            ui.input(|i| i.pointer.primary_down() && i.pointer.press_origin().is_some_and(|p| corner.contains(p)));
        if !down {
            self.corner_down_since = None;
            return;
        }
        let since = *self.corner_down_since.get_or_insert(now);
        if now - since >= self.cfg.operator_hold.as_secs_f64() {
            self.corner_down_since = None;
            self.open_operator();
        }
    }

    pub fn open_operator(&mut self) {
        self.overlay = Some(Overlay::Operator { pin: String::new(), unlocked: false, wrong: false });
    }

    fn operator(&mut self, ui: &mut egui::Ui, l: &Layout, pin: String, unlocked: bool, wrong: bool, now: f64) {
        ui.painter().rect_filled(l.r, 0.0, BG);
        let scrim = ui.interact(l.r, ui.scope_id().with("operator-scrim"), Sense::click());
        let label = self.t(Text::OperatorTitle);
        scrim.widget_info(|| WidgetInfo::labeled(Role::Pane, true, label));
        let r = l.content();
        let p = ui.painter();
        let mut y = r.top();
        y += l.wrapped_left(p, pos2(r.left(), y), self.t(Text::OperatorTitle), l.title(), INK, r.width());
        y += l.s * 0.03;
        let close = Rect::from_min_max(pos2(r.left(), r.bottom() - l.button_h()), r.right_bottom());
        if !unlocked {
            let shown: String =
                "•".repeat(pin.len()) + &"–".repeat(self.cfg.operator_pin.len().saturating_sub(pin.len()));
            y += l.wrapped_left(p, pos2(r.left(), y), self.t(Text::OperatorPin), l.body(), MUTED, r.width());
            y += l.s * 0.01;
            y += l.wrapped_left(p, pos2(r.left(), y), &shown, l.title(), INK, r.width());
            if wrong {
                y += l.wrapped_left(p, pos2(r.left(), y), self.t(Text::OperatorWrongPin), l.body(), RED, r.width());
            }
            y += l.s * 0.03;
            let gap = l.s * 0.02;
            let key = ((r.width() - 2.0 * gap) / 3.0).min((close.top() - y - 4.0 * gap) / 4.0);
            let pad_w = 3.0 * key + 2.0 * gap;
            let x0 = r.center().x - pad_w / 2.0;
            let keys = ["1", "2", "3", "4", "5", "6", "7", "8", "9", "C", "0", ""];
            let mut entered = pin.clone();
            let mut cleared = false;
            for (k, name) in keys.iter().enumerate() {
                if name.is_empty() {
                    continue;
                }
                let rect = Rect::from_min_size(
                    pos2(x0 + (k % 3) as f32 * (key + gap), y + (k / 3) as f32 * (key + gap)),
                    Vec2::splat(key),
                );
                let label = if *name == "C" { self.t(Text::OperatorClear) } else { name };
                if l.button_at(ui, rect, label, PANEL, true).clicked() {
                    if *name == "C" {
                        entered.clear();
                        cleared = true;
                    } else {
                        entered.push_str(name);
                    }
                }
            }
            if entered != pin || cleared {
                let full = entered.len() >= self.cfg.operator_pin.len();
                let ok = full && entered == self.cfg.operator_pin;
                self.overlay = Some(Overlay::Operator {
                    pin: if full { String::new() } else { entered },
                    unlocked: ok,
                    wrong: full && !ok,
                });
                if ok {
                    self.status_asked = None;
                }
            }
        } else {
            if self.status_asked.is_none_or(|t| now - t > 2.0) {
                self.status_asked = Some(now);
                if let Some(c) = &self.client {
                    c.send(Command::Status);
                }
            }
            let lines: Vec<(String, String)> = match &self.status {
                None => vec![("…".into(), String::new())],
                Some(s) => {
                    let stick = match &s.stick {
                        Some((folder, free)) => format!("{folder} ({} MB free)", free / 1_000_000),
                        None => "none".into(),
                    };
                    vec![
                        ("guests / exports".into(), format!("{} / {}", s.guests, s.exports)),
                        (
                            "failures / retakes / walk-aways".into(),
                            format!("{} / {} / {}", s.failures, s.retakes, s.walk_aways),
                        ),
                        (
                            "clothed / body-prior avatars".into(),
                            format!("{} / {}", s.clothed_avatars, s.body_prior_avatars),
                        ),
                        ("last avatar".into(), s.avatar.clone().unwrap_or_else(|| "-".into())),
                        ("state".into(), s.state.name().to_string()),
                        ("stick".into(), stick),
                        ("spool".into(), format!("{} files, {} kB", s.spool_files, s.spool_bytes / 1000)),
                        ("uptime".into(), format!("{} s", s.uptime_s)),
                        (
                            "daemon RSS / fds / clients".into(),
                            format!("{} MB / {} / {}", s.rss_kb / 1000, s.open_fds, s.clients),
                        ),
                    ]
                }
            };
            // Health: a row per part, red where it is not well.
            let health: Vec<(String, String, bool)> = self
                .status
                .iter()
                .flat_map(|s| &s.health)
                .map(|h| (format!("{:?}", h.part).to_lowercase(), h.detail.clone(), h.ok))
                .collect();
            let errors: Vec<String> = match &self.status {
                Some(s) if s.last_errors.is_empty() => vec![self.t(Text::OperatorNoErrors).to_string()],
                Some(s) => s
                    .last_errors
                    .iter()
                    .take(3)
                    .map(|e| {
                        let visit = e.session.map(|v| format!(" visit {v}")).unwrap_or_default();
                        format!("{}{visit}: {}", clock(e.at_s), e.message)
                    })
                    .collect(),
                None => Vec::new(),
            };
            // Portrait: one column, health and errors under it. Landscape: the counters in two columns and health
            // and errors in a third (in fewer, the rows would run under the buttons).
            let columns = if l.portrait { 1 } else { 2 };
            let all_columns = if l.portrait { 1 } else { 3 };
            let per = lines.len().div_ceil(columns);
            let col_w = (r.width() - l.s * 0.04 * (all_columns - 1) as f32) / all_columns as f32;
            let top = y;
            let mut bottoms = vec![y; columns];
            for (i, (k, v)) in lines.into_iter().enumerate() {
                if i > 0 && i % per == 0 {
                    y = top;
                }
                let x = r.left() + (i / per) as f32 * (col_w + l.s * 0.04);
                y += l.wrapped_left(p, pos2(x, y), &k, l.small(), MUTED, col_w);
                y += l.wrapped_left(p, pos2(x, y), &v, l.small(), INK, col_w);
                y += l.s * 0.01;
                bottoms[i / per] = y;
            }
            let (x, w) = (r.left() + (all_columns - 1) as f32 * (col_w + l.s * 0.04), col_w);
            y = if l.portrait { bottoms[0] + l.s * 0.01 } else { top };
            y += l.wrapped_left(p, pos2(x, y), self.t(Text::OperatorHealth), l.body(), INK, w);
            for (part, detail, ok) in health {
                let dot = l.small() * 0.35;
                p.circle_filled(pos2(x + dot, y + l.small() * 0.6), dot, if ok { GREEN } else { RED });
                let text = format!("{part}: {detail}");
                y += l.wrapped_left(p, pos2(x + dot * 4.0, y), &text, l.small(), INK, w - dot * 4.0);
            }
            y += l.s * 0.01;
            y += l.wrapped_left(p, pos2(x, y), self.t(Text::OperatorErrors), l.body(), INK, w);
            for e in errors {
                y += l.wrapped_left(p, pos2(x, y), &e, l.small(), MUTED, w);
            }
            if let Some(reason) = &self.refused {
                l.wrapped_left(p, pos2(x, y + l.s * 0.01), reason, l.small(), RED, w);
            }
            // Wipe spool, stop, power off: one row above Close; the last two ask for a second tap.
            let gap = l.s * 0.02;
            let w3 = (r.width() - 2.0 * gap) / 3.0;
            let row_top = close.top() - l.button_h() - gap;
            let cell =
                |k: usize| Rect::from_min_size(pos2(r.left() + k as f32 * (w3 + gap), row_top), vec2(w3, l.button_h()));
            if self.shutdown_armed.is_some_and(|(_, t)| now - t > 4.0) {
                self.shutdown_armed = None;
            }
            if l.button_at(ui, cell(0), self.t(Text::OperatorWipe), RED, true).clicked() {
                self.act(Command::WipeSpool);
            }
            for (k, power_off, t) in [(1, false, Text::OperatorStop), (2, true, Text::OperatorPowerOff)] {
                let armed = self.shutdown_armed.is_some_and(|(p, _)| p == power_off);
                let label = if armed { self.t(Text::OperatorConfirm) } else { self.t(t) };
                if l.button_at(ui, cell(k), label, if armed { RED } else { PANEL }, true).clicked() {
                    if armed {
                        self.shutdown_armed = None;
                        self.refused = None;
                        self.act(Command::Shutdown { power_off });
                    } else {
                        self.shutdown_armed = Some((power_off, now));
                    }
                }
            }
        }
        if l.button_at(ui, close, self.t(Text::OperatorClose), BLUE, true).clicked() {
            self.overlay = None;
        }
    }
}

/// Sizes derived from the screen (big type, big targets).
pub struct Layout {
    pub r: Rect,
    pub portrait: bool,
    /// The short side.
    pub s: f32,
    pub mm: f32,
}

impl Layout {
    pub fn new(r: Rect, mm: f32) -> Layout {
        Layout { r, portrait: r.height() >= r.width(), s: r.width().min(r.height()), mm }
    }
    fn margin(&self) -> f32 {
        self.s * 0.06
    }
    /// The screen less its margins (and room for the language button at the top).
    pub fn content(&self) -> Rect {
        let m = self.margin();
        Rect::from_min_max(self.r.min + vec2(m, m + self.target() * 0.6), self.r.max - vec2(m, m))
    }
    /// The smallest target side: 15 mm.
    pub fn target(&self) -> f32 {
        MIN_TARGET_MM * self.mm
    }
    pub fn button_h(&self) -> f32 {
        (self.s * 0.095).max(self.target())
    }
    pub fn title(&self) -> f32 {
        self.s * 0.06
    }
    pub fn body(&self) -> f32 {
        self.s * 0.034
    }
    pub fn small(&self) -> f32 {
        self.s * 0.027
    }
    pub fn button(&self) -> f32 {
        self.s * 0.036
    }

    /// Two stacked buttons at the bottom of `area` (side by side in landscape when wide enough).
    fn two_buttons(&self, area: Rect) -> (Rect, Rect) {
        let h = self.button_h();
        let gap = self.s * 0.025;
        if !self.portrait && area.width() > self.s * 1.0 {
            let w = (area.width() - gap) / 2.0;
            let y = area.bottom() - h;
            (
                Rect::from_min_size(pos2(area.left(), y), vec2(w, h)),
                Rect::from_min_size(pos2(area.left() + w + gap, y), vec2(w, h)),
            )
        } else {
            let second = Rect::from_min_max(pos2(area.left(), area.bottom() - h), area.right_bottom());
            let first =
                Rect::from_min_max(pos2(area.left(), second.top() - gap - h), pos2(area.right(), second.top() - gap));
            (first, second)
        }
    }

    /// A touch button: a rounded rectangle with a centred label; at least the minimum target in each direction.
    pub fn button_at(
        &self,
        ui: &mut egui::Ui,
        rect: Rect,
        label: &str,
        fill: Color32,
        enabled: bool,
    ) -> egui::Response {
        let t = self.target();
        let rect = Rect::from_center_size(rect.center(), rect.size().max(Vec2::splat(t)));
        let id = ui.scope_id().with(("button", label, rect.min.x as i32, rect.min.y as i32));
        let resp = ui.interact(rect, id, if enabled { Sense::click() } else { Sense::hover() });
        resp.widget_info(|| WidgetInfo::labeled(Role::Button, enabled, label));
        let fill = if resp.is_pointer_button_down_on() { fill.gamma_multiply(0.7) } else { fill };
        let p = ui.painter();
        p.rect_filled(rect, CornerRadius::same((rect.height() * 0.3).min(40.0) as u8), fill);
        if fill == PANEL || fill == BG {
            p.rect_stroke(
                rect,
                CornerRadius::same((rect.height() * 0.3).min(40.0) as u8),
                Stroke::new(2.0, MUTED),
                egui::StrokeKind::Inside,
            );
        }
        let ink = if fill == GREEN || fill == AMBER { Color32::BLACK } else { INK };
        let size = self.button().min(rect.height() * 0.45);
        let g = p.layout(label.to_string(), FontId::proportional(size), ink, rect.width() * 0.9);
        let pos = rect.center() - g.rect.size() / 2.0;
        p.galley(pos, g, ink);
        resp
    }

    fn centred(&self, p: &egui::Painter, c: Pos2, s: &str, size: f32, colour: Color32) {
        p.text(c, Align2::CENTER_CENTER, s, FontId::proportional(size), colour);
    }

    /// Wrapped text whose block is centred on `top.x`; returns its height.
    fn wrapped_centred(&self, p: &egui::Painter, top: Pos2, s: &str, size: f32, colour: Color32, wrap: f32) -> f32 {
        let mut job = egui::text::LayoutJob::simple(s.to_string(), FontId::proportional(size), colour, wrap);
        job.halign = egui::Align::Center;
        let g = p.layout_job(job);
        let h = g.rect.height();
        p.galley(top, g, colour);
        h
    }

    fn wrapped_left(&self, p: &egui::Painter, top: Pos2, s: &str, size: f32, colour: Color32, wrap: f32) -> f32 {
        let g = p.layout(s.to_string(), FontId::proportional(size), colour, wrap);
        let h = g.rect.height();
        p.galley(top, g, colour);
        h
    }
}

fn fit(content: Vec2, area: Vec2) -> Vec2 {
    let k = (area.x / content.x).min(area.y / content.y);
    content * k
}

/// The pose to copy, drawn over the camera image: feet line, body, A-pose arms.
fn pose_guide(p: &egui::Painter, img: Rect, colour: Color32) {
    let h = img.height() * 0.82;
    let top = img.top() + img.height() * 0.08;
    let cx = img.center().x;
    let at = |x: f32, y: f32| pos2(cx + x * h, top + y * h);
    let stroke = Stroke::new((h * 0.018).max(3.0), colour.gamma_multiply(0.85));
    p.circle_stroke(at(0.0, 0.065), h * 0.06, stroke);
    let (ls, rs) = (at(-0.1, 0.17), at(0.1, 0.17));
    let (lh, rh) = (at(-0.065, 0.5), at(0.065, 0.5));
    let (lf, rf) = (at(-0.09, 1.0), at(0.09, 1.0));
    let a = 40f32.to_radians();
    let arm = 0.36;
    let (lhand, rhand) =
        (at(-0.1 - arm * a.sin(), 0.17 + arm * a.cos()), at(0.1 + arm * a.sin(), 0.17 + arm * a.cos()));
    p.line(vec![lhand, ls, rs, rhand], stroke);
    p.line(vec![ls, lh, lf], stroke);
    p.line(vec![rs, rh, rf], stroke);
    p.line_segment([lh, rh], stroke);
    // The feet line, wider than the stance.
    let y = top + h;
    p.line_segment([pos2(cx - 0.3 * h, y), pos2(cx + 0.3 * h, y)], Stroke::new(stroke.width * 1.6, colour));
}

/// Hours and minutes (UTC) of a Unix time, for the operator's error list.
fn clock(at_s: u64) -> String {
    format!("{:02}:{:02}", at_s / 3600 % 24, at_s / 60 % 60)
}

/// The guest's own skeleton from the pose guide's points (fractions of the frame), drawn over the camera image
/// so the guest sees themselves move into the pose; points the detector is unsure of are left out.
fn guest_skeleton(p: &egui::Painter, img: Rect, points: &[[f32; 3]], colour: Color32) {
    let at = |k: usize| {
        let [x, y, v] = points[k];
        (v >= 0.5).then(|| pos2(img.left() + x * img.width(), img.top() + y * img.height()))
    };
    let stroke = Stroke::new((img.height() * 0.012).max(3.0), colour);
    for (a, b) in SKELETON_BONES {
        if let (Some(a), Some(b)) = (at(a), at(b)) {
            p.line_segment([a, b], stroke);
        }
    }
    for k in 0..points.len() {
        if let Some(c) = at(k) {
            p.circle_filled(c, stroke.width * 1.3, colour);
        }
    }
}

fn tick(p: &egui::Painter, c: Pos2, r: f32, ok: bool) {
    tick_in(p, c, r, ok, if ok { GREEN } else { RED });
}

fn tick_in(p: &egui::Painter, c: Pos2, r: f32, ok: bool, colour: Color32) {
    let s = Stroke::new((r * 0.3).max(2.0), colour);
    if ok {
        p.line(vec![c + vec2(-0.8 * r, 0.0), c + vec2(-0.2 * r, 0.6 * r), c + vec2(0.9 * r, -0.6 * r)], s);
    } else {
        p.line_segment([c + vec2(-0.6 * r, -0.6 * r), c + vec2(0.6 * r, 0.6 * r)], s);
        p.line_segment([c + vec2(0.6 * r, -0.6 * r), c + vec2(-0.6 * r, 0.6 * r)], s);
    }
}

fn spinner(p: &egui::Painter, c: Pos2, r: f32, now: f64, colour: Color32) {
    let start = (now * 4.0) as f32;
    let points: Vec<Pos2> = (0..=24)
        .map(|k| {
            let a = start + k as f32 / 24.0 * 4.5;
            c + r * vec2(a.cos(), a.sin())
        })
        .collect();
    p.line(points, Stroke::new(r * 0.22, colour));
}

fn stick_icon(p: &egui::Painter, c: Pos2, size: f32, colour: Color32) {
    let body = Rect::from_center_size(c + vec2(0.0, size * 0.15), vec2(size * 0.5, size * 0.8));
    p.rect_filled(body, CornerRadius::same((size * 0.08) as u8), colour);
    let plug = Rect::from_center_size(pos2(c.x, body.top() - size * 0.12), vec2(size * 0.3, size * 0.25));
    p.rect_stroke(plug, 0.0, Stroke::new(size * 0.05, colour), egui::StrokeKind::Inside);
}

/// Renders the avatar with the CPU rasterizer when the view changed, and shows it in `rect`.
#[allow(clippy::too_many_arguments)]
fn draw_avatar(
    ui: &mut egui::Ui,
    slot: &mut AvatarSlot,
    model: &Arc<AvatarModel>,
    view: View,
    rect: Rect,
    scale: f32,
    background: Color32,
    gpu: bool,
    last_ms: &mut f64,
) {
    let ppp = ui.ctx().pixels_per_point();
    let w = ((rect.width() * ppp * scale) as u32).max(16);
    let h = ((rect.height() * ppp * scale) as u32).max(16);
    if gpu {
        // Drawn by the GPU when egui renders the frame: the posing is the only CPU work, in the callback.
        let paint = crate::avatar_gpu::AvatarPaint {
            model: model.clone(),
            view,
            size: [w, h],
            background: [background.r(), background.g(), background.b()],
        };
        ui.painter().add(eframe::egui_wgpu::Callback::new_paint_callback(rect, paint));
        *last_ms = 0.0;
        return;
    }
    if slot.drawn != Some((view, [w, h])) || slot.texture.is_none() {
        let t = std::time::Instant::now();
        let rgba = crate::avatar::render(model, &view, w, h, [background.r(), background.g(), background.b()]);
        *last_ms = t.elapsed().as_secs_f64() * 1e3;
        let image = ColorImage::from_rgba_unmultiplied([w as usize, h as usize], &rgba);
        match &mut slot.texture {
            Some(tex) => tex.set(image, TextureOptions::LINEAR),
            None => slot.texture = Some(ui.ctx().load_texture("avatar", image, TextureOptions::LINEAR)),
        }
        slot.drawn = Some((view, [w, h]));
    }
    if let Some(tex) = &slot.texture {
        ui.painter().image(tex.id(), rect, Rect::from_min_max(Pos2::ZERO, pos2(1.0, 1.0)), Color32::WHITE);
    }
}

/// The eframe application: the screens plus the daemon's client.
pub struct App {
    pub booth: BoothUi,
}

impl eframe::App for App {
    fn ui(&mut self, ui: &mut egui::Ui, _frame: &mut eframe::Frame) {
        egui::CentralPanel::default().frame(egui::Frame::NONE).show(ui, |ui| self.booth.ui(ui));
    }
}

/// The client with the egui context as its waker.
pub fn start_client(cfg: &UiConfig, ctx: &egui::Context) -> Client {
    let ctx = ctx.clone();
    Client::start(&cfg.socket, Some(Arc::new(move || ctx.request_repaint())))
}
