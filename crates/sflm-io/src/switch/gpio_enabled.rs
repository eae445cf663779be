//! The input line of a real chip, through `gpiocdev` (uAPI v2, Linux 5.10 and later).

use std::io;

use gpiocdev::line::{Bias, Value};

use super::LineInput;

/// One input line requested from a GPIO chip, released when dropped, and requested again by
/// [`LineInput::reopen`] (a chip that went away and came back).
#[derive(Debug)]
pub struct SwitchLine {
    /// `None` between a reopen's release and its new request.
    request: Option<gpiocdev::Request>,
    chip: String,
    line: u32,
    active_low: bool,
}

impl SwitchLine {
    /// Requests `line` of `chip` (a device path) as an input under the consumer name
    /// `sflm-switch`; with `active_low` the switch is on at the low level (a switch to ground,
    /// with the chip's pull-up asked for). The error is `Some`: the kernel's or the driver's.
    pub fn open(chip: &str, line: u32, active_low: bool) -> Result<Self, Option<io::Error>> {
        let request = request(chip, line, active_low).map_err(Some)?;
        Ok(Self {
            request: Some(request),
            chip: chip.to_string(),
            line,
            active_low,
        })
    }
}

fn request(chip: &str, line: u32, active_low: bool) -> io::Result<gpiocdev::Request> {
    let mut b = gpiocdev::Request::builder();
    b.on_chip(chip).with_consumer("sflm-switch").with_line(line).as_input();
    if active_low {
        // A switch to ground: pulled up while open, so a cut wire reads off.
        b.as_active_low().with_bias(Bias::PullUp);
    } else {
        // A switch to the supply: pulled down while open, so a cut wire reads off.
        b.with_bias(Bias::PullDown);
    }
    b.request().map_err(io::Error::other)
}

impl LineInput for SwitchLine {
    fn is_active(&mut self) -> io::Result<bool> {
        match &self.request {
            Some(r) => r.value(self.line).map(|v| v == Value::Active).map_err(io::Error::other),
            None => Err(io::Error::new(io::ErrorKind::NotConnected, "the line is not requested")),
        }
    }

    fn reopen(&mut self) -> io::Result<()> {
        self.request = None;
        self.request = Some(request(&self.chip, self.line, self.active_low)?);
        Ok(())
    }
}
