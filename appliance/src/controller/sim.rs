//! The simulated controller: the firmware's own logic (`lifelike_firmware::Controller`) running on the host with
//! a clock and button contacts that a test drives, speaking the real reports through [`ControllerTransport`].
//! Clones share one controller, so a test keeps a handle while the link (or the daemon) owns the transport.

use std::collections::VecDeque;
use std::sync::{Arc, Mutex, MutexGuard};

use lifelike_firmware::protocol::DecodeError;
use lifelike_firmware::{BoothState, Config, Controller, Rgb};

use super::{ControllerTransport, LinkError};

/// LEDs on the simulated ring.
pub const LEDS: usize = 16;
/// Buttons on the simulated board: 0 the guest's, 1 the staff's.
pub const BUTTONS: usize = 2;
/// Input reports the host side buffers before dropping new ones, as Linux hidraw does.
const HOST_BUFFER: usize = 64;
/// Contact bounce applied by [`SimulatedController::press`]: toggles every ms for this long at each edge.
const BOUNCE_MS: u32 = 6;

struct Sim {
    config: Config,
    firmware: Controller<BUTTONS>,
    now: u32,
    raw: u8,
    plugged: bool,
    to_host: VecDeque<Vec<u8>>,
    shown: Vec<(u32, BoothState)>,
    refused: Vec<DecodeError>,
}

impl Sim {
    fn record_shown(&mut self) {
        let state = self.firmware.scene(self.now).state;
        if self.shown.last().map(|s| s.1) != Some(state) {
            self.shown.push((self.now, state));
        }
    }

    fn step(&mut self) {
        self.now = self.now.wrapping_add(1);
        self.firmware.step(self.now, self.raw);
        if let Some(report) = self.firmware.poll_input_report(self.now)
            && self.plugged
            && self.to_host.len() < HOST_BUFFER
        {
            self.to_host.push_back(report.to_vec());
        }
        self.record_shown();
    }
}

#[derive(Clone)]
pub struct SimulatedController {
    inner: Arc<Mutex<Sim>>,
}

impl SimulatedController {
    /// Plugged in and booted at time 0.
    pub fn new(config: Config) -> Self {
        let sim = Sim {
            config,
            firmware: Controller::new(config, 0),
            now: 0,
            raw: 0,
            plugged: true,
            to_host: VecDeque::new(),
            shown: vec![(0, BoothState::Off)],
            refused: Vec::new(),
        };
        SimulatedController { inner: Arc::new(Mutex::new(sim)) }
    }

    fn lock(&self) -> MutexGuard<'_, Sim> {
        // A test that panicked while holding the lock has already failed; its data is still what it was.
        self.inner.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// The transport end for a `ControllerLink`.
    pub fn transport(&self) -> SimulatedTransport {
        SimulatedTransport { sim: self.clone(), open: false }
    }

    /// The controller's clock, in ms since it booted first.
    pub fn now(&self) -> u32 {
        self.lock().now
    }

    /// Runs the firmware for `ms` milliseconds with the contacts as they are.
    pub fn advance(&self, ms: u32) {
        let mut sim = self.lock();
        for _ in 0..ms {
            sim.step();
        }
    }

    /// Sets the raw contact of `button` (no bounce).
    pub fn set_button(&self, button: usize, closed: bool) {
        let mut sim = self.lock();
        let bit = 1u8 << button;
        sim.raw = if closed { sim.raw | bit } else { sim.raw & !bit };
    }

    /// A real press: the contact bounces as it closes, is held for `hold_ms`, and bounces as it opens. The whole
    /// press happens under one lock, so a daemon advancing the clock from another thread cannot cut into a bounce.
    pub fn press(&self, button: usize, hold_ms: u32) {
        let mut sim = self.lock();
        let bit = 1u8 << button;
        let set = |sim: &mut Sim, closed: bool| sim.raw = if closed { sim.raw | bit } else { sim.raw & !bit };
        for (closing, settle) in [(true, hold_ms), (false, 0)] {
            for k in 0..BOUNCE_MS {
                set(&mut sim, (k % 2 == 0) == closing);
                sim.step();
            }
            set(&mut sim, closing);
            for _ in 0..settle {
                sim.step();
            }
        }
    }

    /// Pulls the USB cable: the controller loses power, the host loses the device.
    pub fn unplug(&self) {
        let mut sim = self.lock();
        sim.plugged = false;
        sim.to_host.clear();
    }

    /// Plugs it back: the firmware boots again from scratch.
    pub fn plug(&self) {
        let mut sim = self.lock();
        let (config, now) = (sim.config, sim.now);
        sim.firmware = Controller::new(config, now);
        sim.raw = 0;
        sim.plugged = true;
        sim.record_shown();
    }

    /// The ring as it is lit now.
    pub fn ring(&self) -> [Rgb; LEDS] {
        let sim = self.lock();
        let mut leds = [Rgb::OFF; LEDS];
        sim.firmware.render(sim.now, &mut leds);
        leds
    }

    /// The state the ring shows now (the host's, or the watchdog's error).
    pub fn shown(&self) -> BoothState {
        let sim = self.lock();
        sim.firmware.scene(sim.now).state
    }

    /// Every state the ring has shown, in order, with the controller time it began.
    pub fn shown_history(&self) -> Vec<(u32, BoothState)> {
        self.lock().shown.clone()
    }

    /// Output reports the firmware refused.
    pub fn refused(&self) -> Vec<DecodeError> {
        self.lock().refused.clone()
    }
}

/// The host's end of the simulated USB link.
pub struct SimulatedTransport {
    sim: SimulatedController,
    open: bool,
}

impl SimulatedTransport {
    fn open_sim(&self) -> Result<MutexGuard<'_, Sim>, LinkError> {
        let sim = self.sim.lock();
        if self.open && sim.plugged { Ok(sim) } else { Err(LinkError("simulated controller unplugged".into())) }
    }
}

impl ControllerTransport for SimulatedTransport {
    fn connect(&mut self) -> Result<bool, LinkError> {
        self.open = self.sim.lock().plugged;
        Ok(self.open)
    }

    fn send(&mut self, report: &[u8]) -> Result<(), LinkError> {
        let mut sim = self.open_sim()?;
        let now = sim.now;
        // Like a real device, a refused report is the firmware's business: the USB transfer itself succeeded.
        if let Err(e) = sim.firmware.on_output_report(report, now) {
            sim.refused.push(e);
        }
        sim.record_shown();
        Ok(())
    }

    fn receive(&mut self) -> Result<Option<Vec<u8>>, LinkError> {
        Ok(self.open_sim()?.to_host.pop_front())
    }

    fn disconnect(&mut self) {
        self.open = false;
    }
}
