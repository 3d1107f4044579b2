//! The camera images of a dataset: 8-bit RGB, stored as PNG.

use anyhow::{bail, Context, Result};

/// An 8-bit RGB image, rows top to bottom.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RgbImage {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

/// A camera image as a dataset holds it: PNG bytes in the data file (image features), or a frame decoded from
/// the camera's video file (video features, which LeRobot writes by default).
#[derive(Debug, Clone, PartialEq)]
pub enum StoredImage {
    Png(Vec<u8>),
    Decoded(RgbImage),
}

impl StoredImage {
    /// The image's pixels.
    pub fn decode(&self) -> Result<RgbImage> {
        match self {
            StoredImage::Png(bytes) => decode_png(bytes),
            StoredImage::Decoded(image) => Ok(image.clone()),
        }
    }
}

/// The largest image a dataset may hold (pixels): 4096 x 4096, past any robot camera's frame. A PNG header
/// names its size before any pixel, so a corrupt or hostile file could otherwise ask for petabytes.
pub const MAX_PIXELS: u64 = 4096 * 4096;

/// Encodes an image as PNG, as the dataset stores it.
pub fn encode_png(image: &RgbImage) -> Result<Vec<u8>> {
    if image.rgb.len() as u64 != image.width as u64 * image.height as u64 * 3 {
        bail!(
            "an image of {}x{} has {} bytes",
            image.width,
            image.height,
            image.rgb.len()
        );
    }
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, image.width, image.height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header()?;
    writer.write_image_data(&image.rgb)?;
    writer.finish()?;
    Ok(out)
}

/// Decodes a stored PNG.
pub fn decode_png(bytes: &[u8]) -> Result<RgbImage> {
    let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    decoder.set_transformations(png::Transformations::EXPAND);
    let mut reader = decoder.read_info().context("not a PNG")?;
    let (width, height) = (reader.info().width, reader.info().height);
    if width as u64 * height as u64 > MAX_PIXELS {
        bail!("PNG of {width}x{height} pixels: more than {MAX_PIXELS}");
    }
    let mut buf = vec![0; reader.output_buffer_size().context("PNG too large")?];
    let info = reader.next_frame(&mut buf).context("corrupt PNG")?;
    if info.color_type != png::ColorType::Rgb || info.bit_depth != png::BitDepth::Eight {
        bail!(
            "PNG is {:?} {:?}, expected 8-bit RGB",
            info.color_type,
            info.bit_depth
        );
    }
    buf.truncate(info.buffer_size());
    Ok(RgbImage {
        width: info.width,
        height: info.height,
        rgb: buf,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A PNG chunk: length, type, data and the CRC-32 of type and data.
    fn chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
        let mut crc = !0u32;
        for byte in kind.iter().chain(data) {
            crc ^= *byte as u32;
            for _ in 0..8 {
                crc = if crc & 1 == 1 {
                    (crc >> 1) ^ 0xedb8_8320
                } else {
                    crc >> 1
                };
            }
        }
        let mut out = (data.len() as u32).to_be_bytes().to_vec();
        out.extend(kind);
        out.extend(data);
        out.extend((!crc).to_be_bytes());
        out
    }

    #[test]
    fn a_png_header_asking_for_petabytes_is_an_error_not_an_abort() {
        // Found by fuzz/fuzz_targets/dataset_open.rs: a 589828 x 3154116612 header (5.6e15 bytes of RGB) made
        // the reader allocate its output buffer and abort the process. (The fuzz build skips the png crate's
        // CRC checks; here the header's CRC is right, as a hostile file's would be.)
        let mut header = 589_828u32.to_be_bytes().to_vec();
        header.extend(3_154_116_612u32.to_be_bytes());
        header.extend([8, 2, 0, 0, 0]);
        let mut bytes = vec![0x89, b'P', b'N', b'G', 0x0d, 0x0a, 0x1a, 0x0a];
        bytes.extend(chunk(b"IHDR", &header));
        bytes.extend(chunk(
            b"IDAT",
            &[0x78, 0x9c, 0x03, 0x00, 0x00, 0x00, 0x00, 0x01],
        ));
        bytes.extend(chunk(b"IEND", &[]));
        let err = decode_png(&bytes).unwrap_err().to_string();
        assert!(err.contains("589828x3154116612"), "{err}");
    }

    #[test]
    fn an_image_round_trips_and_a_wrong_byte_count_is_refused() {
        let image = RgbImage {
            width: 3,
            height: 2,
            rgb: (0..18).collect(),
        };
        assert_eq!(decode_png(&encode_png(&image).unwrap()).unwrap(), image);
        let short = RgbImage {
            rgb: vec![0; 17],
            ..image
        };
        assert!(encode_png(&short).is_err());
    }
}
