//! GPIO lines of a real chip, through `gpiocdev` (uAPI v2, Linux 5.10 and later).

use std::io;

use gpiocdev::line::{Value, Values};

use super::LineOutput;
use crate::valves::error::OutputError;

/// Output lines requested from a GPIO chip, set together in one ioctl; released when dropped.
#[derive(Debug)]
pub struct GpioLines {
    request: gpiocdev::Request,
    offsets: Vec<u32>,
    values: Values,
}

impl GpioLines {
    /// Requests `lines` (offsets on the chip, `gpioinfo` lists them) of `chip` (`gpiochip0` or a
    /// path such as `/dev/gpiochip0`) as outputs, inactive, under the consumer name `sflm`.
    /// With `active_low`, active is the low level (most relay boards switch on a low input).
    pub fn open(chip: &str, lines: &[u32], active_low: bool) -> Result<Self, OutputError> {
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
        let request = builder.request().map_err(|e| OutputError::Open {
            output: format!("gpio:{chip}"),
            source: io::Error::other(e),
        })?;
        Ok(Self {
            request,
            offsets: lines.to_vec(),
            values: Values::from_offsets(lines),
        })
    }
}

impl LineOutput for GpioLines {
    fn set_lines(&mut self, active: &[bool]) -> io::Result<()> {
        for (&offset, &on) in self.offsets.iter().zip(active) {
            self.values.set(offset, Value::from(on));
        }
        self.request.set_values(&self.values).map_err(io::Error::other)
    }
}
