//! The booth's button-and-light controller: everything the microcontroller decides, and the HID protocol it speaks.
//!
//! `#![no_std]` with no allocator, so the same code runs on the RP2040 board (`board-rp2040/`, glue only) and on the
//! host, in these tests and in the appliance's simulated controller. The appliance's side of the protocol is
//! [`protocol`] too: there is no second description of the reports.
//!
//! Time is milliseconds on a wrapping u32 clock ([`time`]); the board calls [`Controller::step`] every millisecond.
#![no_std]

pub mod controller;
pub mod debounce;
pub mod gesture;
pub mod protocol;
pub mod ring;
pub mod time;
pub mod watchdog;

pub use controller::{Config, Controller};
pub use protocol::{BoothState, ButtonEvent, DecodeError, EventKind, InputReport, OutputReport};
pub use ring::{Rgb, Scene};
