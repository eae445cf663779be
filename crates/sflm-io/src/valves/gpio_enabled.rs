//! GPIO lines of a real chip, through `gpiocdev` (uAPI v2, Linux 5.10 and later).

use std::io;

use gpiocdev::line::{Value, Values};

use super::LineOutput;
use crate::valves::error::OutputError;

/// Output lines requested from a GPIO chip, set together in one ioctl; released when dropped,
/// and requested again by [`LineOutput::reopen`] (a chip that went away and came back).
#[derive(Debug)]
pub struct GpioLines {
    /// `None` between a reopen's release and its new request, and after a request that failed.
    request: Option<gpiocdev::Request>,
    chip: String,
    active_low: bool,
    offsets: Vec<u32>,
    values: Values,
}

impl GpioLines {
    /// Requests `lines` (offsets on the chip, `gpioinfo` lists them) of `chip` (`gpiochip0` or a
    /// path such as `/dev/gpiochip0`) as outputs, inactive, under the consumer name `sflm`.
    /// With `active_low`, active is the low level (most relay boards switch on a low input).
    pub fn open(chip: &str, lines: &[u32], active_low: bool) -> Result<Self, OutputError> {
        let request = request(chip, lines, active_low).map_err(|source| OutputError::Open {
            output: format!("gpio:{chip}"),
            source,
        })?;
        Ok(Self {
            request: Some(request),
            chip: chip.to_string(),
            active_low,
            offsets: lines.to_vec(),
            values: Values::from_offsets(lines),
        })
    }
}

/// Requests `lines` of `chip` as inactive outputs.
fn request(chip: &str, lines: &[u32], active_low: bool) -> io::Result<gpiocdev::Request> {
    let path = if chip.contains('/') {
        chip.to_string()
    } else {
        format!("/dev/{chip}")
    };
    let mut builder = gpiocdev::Request::builder();
    builder.on_chip(&path).with_consumer("sflm").with_lines(lines);
    if active_low {
        builder.as_active_low();
    }
    builder.as_output(Value::Inactive);
    builder.request().map_err(io::Error::other)
}

impl LineOutput for GpioLines {
    fn set_lines(&mut self, active: &[bool]) -> io::Result<()> {
        for (&offset, &on) in self.offsets.iter().zip(active) {
            self.values.set(offset, Value::from(on));
        }
        match &self.request {
            Some(request) => request.set_values(&self.values).map_err(io::Error::other),
            None => Err(io::Error::new(
                io::ErrorKind::NotConnected,
                "the lines are not requested",
            )),
        }
    }

    /// Releases the lines (the kernel refuses a second request of a line already held), then
    /// requests them again, inactive.
    fn reopen(&mut self) -> io::Result<()> {
        self.request = None;
        self.request = Some(request(&self.chip, &self.offsets, self.active_low)?);
        Ok(())
    }
}
