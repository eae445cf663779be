//! Borrowed 8-bit luma images.

use crate::Error;

/// Largest width or height accepted, in pixels.
pub const MAX_DIMENSION_PX: usize = 1 << 15;

/// A borrowed 8-bit luma (grey) image: `height` rows of `width` pixels, rows `stride` bytes apart.
///
/// Row `y` is `data[y * stride .. y * stride + width]`. The view never owns or copies pixels,
/// so a camera buffer or a decoded file can be matched in place.
#[derive(Debug, Clone, Copy)]
pub struct LumaView<'a> {
    data: &'a [u8],
    width: usize,
    height: usize,
    stride: usize,
}

impl<'a> LumaView<'a> {
    /// A view of a tightly packed buffer (`stride == width`).
    pub fn new(data: &'a [u8], width: usize, height: usize) -> Result<Self, Error> {
        Self::with_stride(data, width, height, width)
    }

    /// A view whose rows are `stride` bytes apart.
    pub fn with_stride(data: &'a [u8], width: usize, height: usize, stride: usize) -> Result<Self, Error> {
        for (what, value) in [("width", width), ("height", height)] {
            if !(1..=MAX_DIMENSION_PX).contains(&value) {
                return Err(Error::ImageDimension {
                    what,
                    value,
                    min: 1,
                    max: MAX_DIMENSION_PX,
                });
            }
        }
        if stride < width {
            return Err(Error::ImageDimension {
                what: "stride",
                value: stride,
                min: width,
                max: usize::MAX,
            });
        }
        let needed = stride * (height - 1) + width;
        if data.len() < needed {
            return Err(Error::BufferTooSmall {
                len: data.len(),
                needed,
                width,
                height,
                stride,
            });
        }
        Ok(Self {
            data,
            width,
            height,
            stride,
        })
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Height in pixels.
    pub fn height(&self) -> usize {
        self.height
    }

    /// Bytes from the start of one row to the next.
    pub fn stride(&self) -> usize {
        self.stride
    }

    /// Rows `y0 .. y0 + rows` as one slice (`stride` bytes apart, the last one `width` long).
    ///
    /// # Panics
    /// If the rows are not all inside the image.
    pub(crate) fn rows(&self, y0: usize, rows: usize) -> &'a [u8] {
        assert!(rows >= 1 && y0 + rows <= self.height);
        &self.data[y0 * self.stride..(y0 + rows - 1) * self.stride + self.width]
    }

    /// Row `y` as a slice of `width` pixels.
    ///
    /// # Panics
    /// If `y >= height`; the matchers only ask for rows they validated.
    pub fn row(&self, y: usize) -> &'a [u8] {
        let start = y * self.stride;
        &self.data[start..start + self.width]
    }

    /// The pixel at column `x`, row `y`.
    ///
    /// # Panics
    /// If `(x, y)` is outside the image.
    pub fn get(&self, x: usize, y: usize) -> u8 {
        self.row(y)[x]
    }
}

/// Checks that two frames of a pair have the same size.
pub(crate) fn check_same_size(a: &LumaView<'_>, b: &LumaView<'_>) -> Result<(), Error> {
    if a.width != b.width || a.height != b.height {
        return Err(Error::SizeMismatch {
            a_width: a.width,
            a_height: a.height,
            b_width: b.width,
            b_height: b.height,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_follow_the_stride() {
        let data: Vec<u8> = (0..20).collect();
        let view = LumaView::with_stride(&data, 3, 4, 5).unwrap();
        assert_eq!(view.row(2), &[10, 11, 12]);
        assert_eq!(view.get(1, 3), 16);
    }

    #[test]
    fn short_buffer_is_refused() {
        let data = [0u8; 11];
        let err = LumaView::new(&data, 3, 4).unwrap_err();
        assert_eq!(
            err,
            Error::BufferTooSmall {
                len: 11,
                needed: 12,
                width: 3,
                height: 4,
                stride: 3
            }
        );
    }

    #[test]
    fn zero_and_narrow_stride_are_refused() {
        assert!(matches!(
            LumaView::new(&[], 0, 1),
            Err(Error::ImageDimension { what: "width", .. })
        ));
        assert!(matches!(
            LumaView::with_stride(&[0; 16], 4, 2, 3),
            Err(Error::ImageDimension { what: "stride", .. })
        ));
    }

    #[test]
    fn sizes_must_match() {
        let d = [0u8; 12];
        let a = LumaView::new(&d, 3, 4).unwrap();
        let b = LumaView::new(&d, 4, 3).unwrap();
        assert!(check_same_size(&a, &a).is_ok());
        assert!(matches!(check_same_size(&a, &b), Err(Error::SizeMismatch { .. })));
    }
}
