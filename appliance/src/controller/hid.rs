//! The controller over USB HID through hidapi (its pure-Rust Linux backend: hidraw, found through sysfs).

use hidapi::{HidApi, HidDevice};
use lifelike_firmware::protocol::{USB_PRODUCT_ID, USB_VENDOR_ID, VENDOR_USAGE_PAGE};

use super::{ControllerTransport, LinkError};

/// Larger than any report, so a device that sends something longer is seen as malformed rather than cut short.
const READ_BUFFER: usize = 64;

/// Opens the first HID interface with the vendor and product id and the controller's usage page.
pub struct HidapiTransport {
    vendor_id: u16,
    product_id: u16,
    api: Option<HidApi>,
    device: Option<HidDevice>,
}

impl HidapiTransport {
    /// The production ids (`lifelike_firmware::protocol`).
    pub fn new() -> Self {
        Self::with_ids(USB_VENDOR_ID, USB_PRODUCT_ID)
    }

    pub fn with_ids(vendor_id: u16, product_id: u16) -> Self {
        HidapiTransport { vendor_id, product_id, api: None, device: None }
    }
}

impl Default for HidapiTransport {
    fn default() -> Self {
        Self::new()
    }
}

fn hid_error(context: &str, e: hidapi::HidError) -> LinkError {
    LinkError(format!("{context}: {e}"))
}

impl ControllerTransport for HidapiTransport {
    fn connect(&mut self) -> Result<bool, LinkError> {
        self.device = None;
        let api = match &mut self.api {
            Some(api) => {
                api.refresh_devices().map_err(|e| hid_error("listing HID devices", e))?;
                api
            }
            None => self.api.insert(HidApi::new().map_err(|e| hid_error("starting hidapi", e))?),
        };
        // Usage page 0: a backend that could not read the descriptor; the version check still guards the reports.
        let info = api.device_list().find(|d| {
            d.vendor_id() == self.vendor_id
                && d.product_id() == self.product_id
                && (d.usage_page() == VENDOR_USAGE_PAGE || d.usage_page() == 0)
        });
        let Some(info) = info else { return Ok(false) };
        let device = info.open_device(api).map_err(|e| hid_error("opening the controller", e))?;
        device.set_blocking_mode(false).map_err(|e| hid_error("setting non-blocking reads", e))?;
        self.device = Some(device);
        Ok(true)
    }

    fn send(&mut self, report: &[u8]) -> Result<(), LinkError> {
        let device = self.device.as_ref().ok_or_else(|| LinkError("not open".into()))?;
        let written = device.write(report).map_err(|e| hid_error("writing to the controller", e))?;
        if written != report.len() {
            return Err(LinkError(format!("wrote {written} of {} bytes", report.len())));
        }
        Ok(())
    }

    fn receive(&mut self) -> Result<Option<Vec<u8>>, LinkError> {
        let device = self.device.as_ref().ok_or_else(|| LinkError("not open".into()))?;
        let mut buf = [0u8; READ_BUFFER];
        let n = device.read_timeout(&mut buf, 0).map_err(|e| hid_error("reading from the controller", e))?;
        Ok((n > 0).then(|| buf[..n].to_vec()))
    }

    fn disconnect(&mut self) {
        self.device = None;
    }
}
