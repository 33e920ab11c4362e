//! Decoding camera frames of `sensor_msgs/CompressedImage` messages (PNG or JPEG, recognised by
//! their magic bytes, whatever the `format` string says) into RGB8 images. PNG palette,
//! grayscale, alpha and 16-bit images are normalised to RGB8; JPEG goes through zune-jpeg.

use crate::image::RgbImage;

/// Decodes one frame; the error says what was wrong (for `EpisodeError::BadMessage`).
pub fn decode_frame(bytes: &[u8]) -> Result<RgbImage, String> {
    if bytes.starts_with(&[0x89, b'P', b'N', b'G']) {
        decode_png(bytes)
    } else if bytes.starts_with(&[0xFF, 0xD8]) {
        decode_jpeg(bytes)
    } else {
        Err("frame is neither PNG nor JPEG (unknown magic bytes)".into())
    }
}

fn decode_png(bytes: &[u8]) -> Result<RgbImage, String> {
    let mut decoder = png::Decoder::new(std::io::Cursor::new(bytes));
    decoder.set_transformations(png::Transformations::EXPAND | png::Transformations::STRIP_16);
    let mut reader = decoder
        .read_info()
        .map_err(|e| format!("invalid PNG: {e}"))?;
    let size = reader
        .output_buffer_size()
        .ok_or("PNG dimensions too large")?;
    crate::image::check_png_size(size, bytes.len())?;
    let mut buffer = vec![0; size];
    let info = reader
        .next_frame(&mut buffer)
        .map_err(|e| format!("invalid PNG: {e}"))?;
    buffer.truncate(info.buffer_size());
    let data = match info.color_type {
        png::ColorType::Rgb => buffer,
        png::ColorType::Rgba => buffer
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect(),
        png::ColorType::Grayscale => buffer.iter().flat_map(|&g| [g, g, g]).collect(),
        png::ColorType::GrayscaleAlpha => buffer
            .chunks_exact(2)
            .flat_map(|p| [p[0], p[0], p[0]])
            .collect(),
        png::ColorType::Indexed => return Err("PNG palette was not expanded".into()),
    };
    Ok(RgbImage {
        width: info.width,
        height: info.height,
        data,
    })
}

fn decode_jpeg(bytes: &[u8]) -> Result<RgbImage, String> {
    use zune_jpeg::zune_core::{
        bytestream::ZCursor, colorspace::ColorSpace, options::DecoderOptions,
    };
    let options = DecoderOptions::default().jpeg_set_out_colorspace(ColorSpace::RGB);
    let mut decoder = zune_jpeg::JpegDecoder::new_with_options(ZCursor::new(bytes), options);
    decoder
        .decode_headers()
        .map_err(|e| format!("invalid JPEG: {e:?}"))?;
    let (width, height) = decoder.dimensions().ok_or("JPEG without dimensions")?;
    // A JPEG codes each 8×8 block of each component in at least one bit (its DC difference's
    // Huffman code), so a header declaring more blocks than the file has bits is a lie;
    // refused before the pixels are allocated.
    let blocks = width.div_ceil(8).saturating_mul(height.div_ceil(8));
    if blocks > bytes.len().saturating_mul(8) {
        return Err(format!(
            "invalid JPEG: its header declares {width}×{height} pixels, more than its {} bytes \
             can hold",
            bytes.len()
        ));
    }
    let data = decoder
        .decode()
        .map_err(|e| format!("invalid JPEG: {e:?}"))?;
    if data.len() != width * height * 3 {
        return Err(format!(
            "JPEG decoded to {} bytes, expected {width}×{height}×3",
            data.len()
        ));
    }
    Ok(RgbImage {
        width: width as u32,
        height: height as u32,
        data,
    })
}

/// The raw encodings [`decode_raw_frame`] converts (`sensor_msgs/Image`'s `encoding`).
pub const RAW_ENCODINGS: [&str; 3] = ["rgb8", "bgr8", "mono8"];

/// Converts a raw `sensor_msgs/Image` (rgb8, bgr8 or mono8, `step` bytes per row) to RGB8.
pub fn decode_raw_frame(
    width: u32,
    height: u32,
    encoding: &str,
    step: u32,
    data: &[u8],
) -> Result<RgbImage, String> {
    let channels = match encoding {
        "rgb8" | "bgr8" => 3,
        "mono8" => 1,
        other => {
            return Err(format!(
                "raw image encoding `{other}` is not read (only {})",
                RAW_ENCODINGS.join(", ")
            ));
        }
    };
    let row = width as usize * channels;
    let step = step as usize;
    if step < row || data.len() < step * (height as usize).saturating_sub(1) + row {
        return Err(format!(
            "{width}×{height} `{encoding}` image needs {row} bytes per row, the message has              step {step} and {} bytes",
            data.len()
        ));
    }
    let mut out = Vec::with_capacity(width as usize * height as usize * 3);
    for y in 0..height as usize {
        let line = &data[y * step..y * step + row];
        match encoding {
            "rgb8" => out.extend_from_slice(line),
            "bgr8" => out.extend(line.chunks_exact(3).flat_map(|p| [p[2], p[1], p[0]])),
            _ => out.extend(line.iter().flat_map(|&g| [g, g, g])),
        }
    }
    Ok(RgbImage {
        width,
        height,
        data: out,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn png_frames_decode_and_garbage_is_an_error() {
        let mut image = RgbImage::filled(7, 5, [1, 2, 3]);
        image.set(6, 4, [200, 100, 50]);
        let back = decode_frame(&image.to_png().unwrap()).unwrap();
        assert_eq!(back, image);
        assert!(decode_frame(b"not an image").is_err());
        assert!(decode_frame(&[0x89, b'P', b'N', b'G', 0, 0]).is_err());
        assert!(decode_frame(&[0xFF, 0xD8, 0xFF, 0x00]).is_err());
    }

    #[test]
    fn raw_frames_convert_with_their_row_step_and_others_are_named() {
        // 2×2 bgr8 with a padded step of 8 bytes per row.
        let data = [1, 2, 3, 4, 5, 6, 0, 0, 7, 8, 9, 10, 11, 12, 0, 0];
        let image = decode_raw_frame(2, 2, "bgr8", 8, &data).unwrap();
        assert_eq!(image.get(0, 0), [3, 2, 1]);
        assert_eq!(image.get(1, 1), [12, 11, 10]);
        let mono = decode_raw_frame(1, 1, "mono8", 1, &[9]).unwrap();
        assert_eq!(mono.get(0, 0), [9, 9, 9]);
        let error = decode_raw_frame(1, 1, "16UC1", 2, &[0, 0]).unwrap_err();
        assert!(error.contains("16UC1"), "{error}");
        assert!(decode_raw_frame(2, 2, "rgb8", 6, &[0; 10]).is_err());
    }
}
