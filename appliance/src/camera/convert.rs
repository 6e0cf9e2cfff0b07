//! Camera buffers to the core's 8-bit sRGB image: packed YUYV (4:2:2) with the colour matrix and range the driver
//! reports, and MJPEG (a JPEG per buffer, often without Huffman tables).

use image::RgbImage;

/// The YCbCr -> R'G'B' matrix (the luma weights Kr, Kb of the standard).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Matrix {
    Bt601,
    Bt709,
}

/// Whether Y' spans 16..235 and Cb/Cr 16..240 (limited, "studio") or both use 0..255 (full).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Range {
    Limited,
    Full,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Ycbcr {
    pub matrix: Matrix,
    pub range: Range,
}

impl Ycbcr {
    /// What a UVC webcam's YUYV is when the driver says nothing else: BT.601, limited range.
    pub const WEBCAM: Ycbcr = Ycbcr { matrix: Matrix::Bt601, range: Range::Limited };

    /// The encoding V4L2 implies for a colorspace code and quantization code (0 = default) when the driver leaves
    /// the YCbCr encoding at its default: BT.709 for Rec. 709, BT.601 otherwise (SMPTE 170M, sRGB, JPEG, ...);
    /// full range only for the JPEG colorspace or when asked explicitly (`V4L2_MAP_*_DEFAULT`).
    pub fn from_v4l2(colorspace: u32, quantization: u32) -> Ycbcr {
        const REC709: u32 = 3;
        const JPEG: u32 = 7;
        const FULL_RANGE: u32 = 1;
        const LIMITED_RANGE: u32 = 2;
        let matrix = if colorspace == REC709 { Matrix::Bt709 } else { Matrix::Bt601 };
        let range = match quantization {
            FULL_RANGE => Range::Full,
            LIMITED_RANGE => Range::Limited,
            _ if colorspace == JPEG => Range::Full,
            _ => Range::Limited,
        };
        Ycbcr { matrix, range }
    }

    fn weights(self) -> (f64, f64) {
        match self.matrix {
            Matrix::Bt601 => (0.299, 0.114),
            Matrix::Bt709 => (0.2126, 0.0722),
        }
    }

    /// The conversion in 16.16 fixed point: (luma scale, luma offset, cr->r, cb->g, cr->g, cb->b).
    fn coefficients(self) -> [i32; 6] {
        let (kr, kb) = self.weights();
        let kg = 1.0 - kr - kb;
        let (y_scale, c_scale, y0) = match self.range {
            Range::Limited => (255.0 / 219.0, 255.0 / 224.0, 16),
            Range::Full => (1.0, 1.0, 0),
        };
        let fixed = |v: f64| (v * 65536.0).round() as i32;
        [
            fixed(y_scale),
            y0,
            fixed(2.0 * (1.0 - kr) * c_scale),
            fixed(2.0 * kb * (1.0 - kb) / kg * c_scale),
            fixed(2.0 * kr * (1.0 - kr) / kg * c_scale),
            fixed(2.0 * (1.0 - kb) * c_scale),
        ]
    }
}

/// Packed YUYV (Y0 U Y1 V per two pixels) with `stride` bytes per row (at least 2 * width) to RGB.
pub fn yuyv_to_rgb(data: &[u8], width: u32, height: u32, stride: u32, encoding: Ycbcr) -> Result<RgbImage, String> {
    if width == 0 || height == 0 || !width.is_multiple_of(2) {
        return Err(format!("YUYV needs an even, non-zero width (got {width}x{height})"));
    }
    let row = 2 * width as usize;
    let stride = if stride == 0 { row } else { stride as usize };
    if stride < row {
        return Err(format!("YUYV stride {stride} is shorter than a row of {width} pixels ({row} bytes)"));
    }
    // The last row needs no padding after it.
    let needed = stride * (height as usize - 1) + row;
    if data.len() < needed {
        return Err(format!("YUYV buffer of {} bytes is short: {width}x{height} needs {needed}", data.len()));
    }
    let [ys, y0, crr, cbg, crg, cbb] = encoding.coefficients();
    let clamp = |v: i32| ((v + 32768) >> 16).clamp(0, 255) as u8;
    let mut out = vec![0u8; width as usize * height as usize * 3];
    for (y, dst) in out.chunks_exact_mut(width as usize * 3).enumerate() {
        let src = &data[y * stride..y * stride + row];
        for (quad, px) in src.chunks_exact(4).zip(dst.chunks_exact_mut(6)) {
            let (u, v) = (quad[1] as i32 - 128, quad[3] as i32 - 128);
            let (r, g, b) = (crr * v, -cbg * u - crg * v, cbb * u);
            for (k, luma) in [quad[0], quad[2]].into_iter().enumerate() {
                let l = ys * (luma as i32 - y0);
                px[3 * k] = clamp(l + r);
                px[3 * k + 1] = clamp(l + g);
                px[3 * k + 2] = clamp(l + b);
            }
        }
    }
    Ok(RgbImage::from_raw(width, height, out).expect("the buffer has width * height * 3 bytes"))
}

/// One MJPEG buffer to RGB. UVC cameras often leave out the Huffman tables (the decoder is then meant to use the
/// standard tables of JPEG Annex K.3, as Motion-JPEG in AVI does). A buffer without a DHT segment also gets the
/// `AVI1` APP0 marker, under which zune-jpeg (image's decoder) loads those tables (0.5.15 decodes such buffers
/// without it too; the marker keeps that from depending on the version). The tests check that a JPEG with its
/// tables stripped decodes exactly as the original.
pub fn mjpeg_to_rgb(data: &[u8]) -> Result<RgbImage, String> {
    if data.len() < 4 || data[0..2] != [0xFF, 0xD8] {
        return Err(format!("MJPEG buffer of {} bytes does not start with a JPEG SOI marker", data.len()));
    }
    let decode = |bytes: &[u8]| {
        image::load_from_memory_with_format(bytes, image::ImageFormat::Jpeg)
            .map(|i| i.to_rgb8())
            .map_err(|e| format!("MJPEG buffer of {} bytes: {e}", data.len()))
    };
    // The decoder pads a short buffer silently; a camera that lost part of a USB transfer must not give a frame.
    // Inside entropy-coded data 0xFF is always stuffed or a restart marker, so FF D9 after the scan is the end.
    let scan = scan_start(data).ok_or_else(|| format!("MJPEG buffer of {} bytes has no image scan", data.len()))?;
    if !data[scan..].windows(2).any(|w| w == [0xFF, 0xD9]) {
        return Err(format!("MJPEG buffer of {} bytes is truncated (no end-of-image marker)", data.len()));
    }
    if has_huffman_tables(data) {
        decode(data)
    } else {
        let mut marked = Vec::with_capacity(data.len() + 9);
        marked.extend_from_slice(&data[..2]);
        marked.extend_from_slice(&[0xFF, 0xE0, 0x00, 0x07, b'A', b'V', b'I', b'1', 0x00]);
        marked.extend_from_slice(&data[2..]);
        decode(&marked)
    }
}

/// Walks the marker segments before the first SOS (entropy-coded data follows it): whether a DHT segment is among
/// them, and where the SOS is.
fn walk(data: &[u8]) -> (bool, Option<usize>) {
    let mut i = 2;
    let mut dht = false;
    while i + 4 <= data.len() {
        if data[i] != 0xFF {
            return (dht, None);
        }
        match data[i + 1] {
            0xC4 => {
                dht = true;
                i += 2 + u16::from_be_bytes([data[i + 2], data[i + 3]]) as usize;
            }
            0xDA => return (dht, Some(i)),
            0xD9 => return (dht, None),
            // Fill bytes and markers without a length.
            0xFF => i += 1,
            0x01 | 0xD0..=0xD7 => i += 2,
            _ => i += 2 + u16::from_be_bytes([data[i + 2], data[i + 3]]) as usize,
        }
    }
    (dht, None)
}

/// Whether a DHT segment comes before the first SOS.
pub fn has_huffman_tables(data: &[u8]) -> bool {
    walk(data).0
}

fn scan_start(data: &[u8]) -> Option<usize> {
    walk(data).1
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limited_range_black_and_white_are_the_ends() {
        let data = [16, 128, 235, 128];
        let rgb = yuyv_to_rgb(&data, 2, 1, 0, Ycbcr::WEBCAM).unwrap();
        assert_eq!(rgb.as_raw(), &[0, 0, 0, 255, 255, 255]);
        let full = yuyv_to_rgb(&[0, 128, 255, 128], 2, 1, 0, Ycbcr { matrix: Matrix::Bt709, range: Range::Full });
        assert_eq!(full.unwrap().as_raw(), &[0, 0, 0, 255, 255, 255]);
    }

    #[test]
    fn v4l2_defaults() {
        assert_eq!(Ycbcr::from_v4l2(0, 0), Ycbcr::WEBCAM);
        assert_eq!(Ycbcr::from_v4l2(8, 0), Ycbcr::WEBCAM);
        assert_eq!(Ycbcr::from_v4l2(3, 0), Ycbcr { matrix: Matrix::Bt709, range: Range::Limited });
        assert_eq!(Ycbcr::from_v4l2(7, 0), Ycbcr { matrix: Matrix::Bt601, range: Range::Full });
        assert_eq!(Ycbcr::from_v4l2(1, 1), Ycbcr { matrix: Matrix::Bt601, range: Range::Full });
    }
}
