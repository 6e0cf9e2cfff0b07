//! The controller on an RP2040: pins, USB HID and the LED ring around `lifelike_firmware::Controller`, which holds
//! every decision. Wiring: guest button GPIO2, staff button GPIO3 (to ground, internal pull-ups), a WS2812 ring of
//! `LEDS` on GPIO16 through a 3.3 V -> 5 V level shifter.
#![no_std]
#![no_main]

use embedded_hal::digital::InputPin;
use lifelike_firmware::protocol::{
    INPUT_REPORT_LEN, OUTPUT_REPORT_LEN, REPORT_DESCRIPTOR, USB_PRODUCT_ID, USB_VENDOR_ID,
};
use lifelike_firmware::{Config, Controller, Rgb};
use panic_halt as _;
use rp2040_hal::{self as hal, Clock, pac, pio::PIOExt};
use smart_leds::{RGB8, SmartLedsWrite};
use usb_device::bus::UsbBusAllocator;
use usb_device::device::{StringDescriptors, UsbDeviceBuilder, UsbVidPid};
use usbd_hid::hid_class::HIDClass;

#[unsafe(link_section = ".boot2")]
#[used]
pub static BOOT2_FIRMWARE: [u8; 256] = rp2040_boot2::BOOT_LOADER_W25Q080;

const XOSC_HZ: u32 = 12_000_000;
const LEDS: usize = 16;
/// The ring is redrawn this often (a 16-LED WS2812 frame takes about 0.5 ms to clock out).
const FRAME_MS: u32 = 10;

#[hal::entry]
fn main() -> ! {
    let mut pac = pac::Peripherals::take().unwrap();
    let mut watchdog = hal::Watchdog::new(pac.WATCHDOG);
    let clocks = hal::clocks::init_clocks_and_plls(
        XOSC_HZ,
        pac.XOSC,
        pac.CLOCKS,
        pac.PLL_SYS,
        pac.PLL_USB,
        &mut pac.RESETS,
        &mut watchdog,
    )
    .ok()
    .unwrap();
    let timer = hal::Timer::new(pac.TIMER, &mut pac.RESETS, &clocks);
    let sio = hal::Sio::new(pac.SIO);
    let pins = hal::gpio::Pins::new(pac.IO_BANK0, pac.PADS_BANK0, sio.gpio_bank0, &mut pac.RESETS);
    let mut guest = pins.gpio2.into_pull_up_input();
    let mut staff = pins.gpio3.into_pull_up_input();

    let (mut pio, sm0, _, _, _) = pac.PIO0.split(&mut pac.RESETS);
    let mut ring = ws2812_pio::Ws2812::new(
        pins.gpio16.into_function(),
        &mut pio,
        sm0,
        clocks.peripheral_clock.freq(),
        timer.count_down(),
    );

    let bus = UsbBusAllocator::new(hal::usb::UsbBus::new(
        pac.USBCTRL_REGS,
        pac.USBCTRL_DPRAM,
        clocks.usb_clock,
        true,
        &mut pac.RESETS,
    ));
    // Polled every 1 ms: a press reaches the booth within a millisecond of being recognised.
    let mut hid = HIDClass::new(&bus, &REPORT_DESCRIPTOR, 1);
    let mut usb = UsbDeviceBuilder::new(&bus, UsbVidPid(USB_VENDOR_ID, USB_PRODUCT_ID))
        .strings(&[StringDescriptors::default()
            .manufacturer("Lifelike")
            .product("Lifelike booth controller")
            .serial_number("0001")])
        .unwrap()
        .build();

    let millis = || (timer.get_counter().ticks() / 1000) as u32;
    let mut controller: Controller<2> = Controller::new(Config::default(), millis());
    let mut last_step = millis();
    let mut last_frame = last_step;
    // A report taken from the controller stays here until the IN endpoint accepts it, so none is lost.
    let mut pending: Option<[u8; INPUT_REPORT_LEN]> = None;
    let mut out = [0u8; 64];
    let mut leds = [Rgb::OFF; LEDS];

    loop {
        usb.poll(&mut [&mut hid]);
        let now = millis();
        if let Ok(n) = hid.pull_raw_output(&mut out) {
            // A refused report is ignored; the watchdog turns a persistently wrong host into the error ring.
            let _ = controller.on_output_report(&out[..n.min(OUTPUT_REPORT_LEN + 1)], now);
        }
        while now.wrapping_sub(last_step) > 0 {
            last_step = last_step.wrapping_add(1);
            let raw = u8::from(guest.is_low().unwrap_or(false)) | u8::from(staff.is_low().unwrap_or(false)) << 1;
            controller.step(last_step, raw);
        }
        if pending.is_none() {
            pending = controller.poll_input_report(now);
        }
        if let Some(report) = pending
            && hid.push_raw_input(&report).is_ok()
        {
            pending = None;
        }
        if now.wrapping_sub(last_frame) >= FRAME_MS {
            last_frame = now;
            controller.render(now, &mut leds);
            let _ = ring.write(leds.iter().map(|c| RGB8::new(c.r, c.g, c.b)));
        }
    }
}
