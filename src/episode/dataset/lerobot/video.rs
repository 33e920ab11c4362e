//! Frames of a LeRobot `video` feature: the MP4 files under `videos/<feature>/` (LeRobot encodes
//! AV1 yuv420p by default, one file holding many episodes one after another), decoded by the
//! `ffmpeg` program — the library LeRobot's own readers (PyAV, TorchCodec) wrap.
//!
//! ffmpeg is asked for the decoder's own yuv420p planes, not RGB: a conforming AV1 or H.264
//! decoder gives the same planes on every machine, while RGB conversion differs between
//! ffmpeg versions and CPUs. The conversion to RGB is done here, with the stream's matrix
//! (BT.709 when ffprobe says so, else BT.601, as ffmpeg assumes for untagged streams) and range
//! (full when tagged `pc`, else limited), chroma taken from the 2×2 block a pixel lies in.
//! Frame n of a file is the one shown at n / fps (LeRobot writes constant-rate files, and an
//! episode's frame k at `from_timestamp` + k / fps).

use super::error::LeRobotError;
use crate::image::RgbImage;
use std::collections::{BTreeMap, BTreeSet};
use std::io::Read;
use std::path::Path;
use std::process::{Command, Stdio};

const FFMPEG_FIX: &str = "install ffmpeg (Debian and Ubuntu: `apt-get install ffmpeg`), or \
                          record the dataset with images (LeRobot's `use_videos=False`)";

/// Whether the `ffmpeg` program runs here (video features need it).
pub fn ffmpeg_runs() -> bool {
    Command::new("ffmpeg")
        .arg("-version")
        .output()
        .is_ok_and(|o| o.status.success())
}

/// How a stream's YUV values map to RGB.
#[derive(Clone, Copy, Debug, PartialEq)]
struct ColorModel {
    /// Kr and Kb of the matrix (BT.601: 0.299, 0.114; BT.709: 0.2126, 0.0722).
    kr: f64,
    kb: f64,
    full_range: bool,
}

impl ColorModel {
    /// From ffprobe's `color_space` and `color_range`.
    fn from_tags(space: &str, range: &str) -> Self {
        let (kr, kb) = match space {
            "bt709" => (0.2126, 0.0722),
            _ => (0.299, 0.114),
        };
        Self {
            kr,
            kb,
            full_range: range == "pc",
        }
    }

    fn rgb(&self, y: u8, u: u8, v: u8) -> [u8; 3] {
        let (y, u, v) = (f64::from(y), f64::from(u) - 128.0, f64::from(v) - 128.0);
        let (y, u, v) = if self.full_range {
            (y, u, v)
        } else {
            (
                (y - 16.0) * 255.0 / 219.0,
                u * 255.0 / 224.0,
                v * 255.0 / 224.0,
            )
        };
        let kg = 1.0 - self.kr - self.kb;
        let r = y + 2.0 * (1.0 - self.kr) * v;
        let b = y + 2.0 * (1.0 - self.kb) * u;
        let g = (y - self.kr * r - self.kb * b) / kg;
        [r, g, b].map(|c| c.round().clamp(0.0, 255.0) as u8)
    }
}

/// One yuv420p frame → RGB.
fn to_rgb(planes: &[u8], width: u32, height: u32, model: ColorModel) -> RgbImage {
    let (w, h) = (width as usize, height as usize);
    let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
    let (luma, chroma) = planes.split_at(w * h);
    let (u_plane, v_plane) = chroma.split_at(cw * ch);
    let mut data = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        for x in 0..w {
            let c = (y / 2) * cw + x / 2;
            data.extend(model.rgb(luma[y * w + x], u_plane[c], v_plane[c]));
        }
    }
    RgbImage {
        width,
        height,
        data,
    }
}

/// ffprobe's `color_space` and `color_range` of the first video stream.
fn color_model(path: &Path) -> Result<ColorModel, LeRobotError> {
    let output = Command::new("ffprobe")
        .args(["-v", "error", "-select_streams", "v:0", "-show_entries"])
        .args(["stream=color_space,color_range", "-of", "default=nw=1"])
        .arg(path)
        .output()
        .map_err(|e| LeRobotError::new(path, format!("ffprobe cannot run ({e})"), FFMPEG_FIX))?;
    if !output.status.success() {
        return Err(LeRobotError::new(
            path,
            format!(
                "ffprobe cannot read the video: {}",
                String::from_utf8_lossy(&output.stderr).trim()
            ),
            "the file is damaged: copy the dataset again",
        ));
    }
    let text = String::from_utf8_lossy(&output.stdout);
    let tag = |key: &str| {
        (text.lines())
            .find_map(|l| l.strip_prefix(key)?.strip_prefix('='))
            .unwrap_or("")
            .to_string()
    };
    Ok(ColorModel::from_tags(
        &tag("color_space"),
        &tag("color_range"),
    ))
}

/// Frames `wanted` (numbers from 0) of the video at `path`, `width`×`height` as `info.json`
/// says; the file is decoded in order up to the last one wanted.
pub fn decode_video_frames(
    path: &Path,
    wanted: &BTreeSet<usize>,
    width: u32,
    height: u32,
) -> Result<BTreeMap<usize, RgbImage>, LeRobotError> {
    let Some(&last) = wanted.last() else {
        return Ok(BTreeMap::new());
    };
    if !path.is_file() {
        return Err(LeRobotError::new(
            path,
            "is missing: the episode's frames are in it",
            "copy the whole dataset folder, `videos/` included",
        ));
    }
    let model = color_model(path)?;
    let mut child = Command::new("ffmpeg")
        .args(["-nostdin", "-v", "error", "-i"])
        .arg(path)
        .args([
            "-map",
            "0:v:0",
            "-fps_mode",
            "passthrough",
            "-f",
            "rawvideo",
        ])
        .args(["-pix_fmt", "yuv420p", "-"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .map_err(|e| LeRobotError::new(path, format!("ffmpeg cannot run ({e})"), FFMPEG_FIX))?;
    let (w, h) = (width as usize, height as usize);
    let frame_bytes = w * h + 2 * w.div_ceil(2) * h.div_ceil(2);
    let mut stdout = child.stdout.take().expect("piped");
    let mut frames = BTreeMap::new();
    let mut buffer = vec![0u8; frame_bytes];
    let mut decoded = 0usize;
    while decoded <= last {
        if stdout.read_exact(&mut buffer).is_err() {
            break;
        }
        if wanted.contains(&decoded) {
            frames.insert(decoded, to_rgb(&buffer, width, height, model));
        }
        decoded += 1;
    }
    drop(stdout);
    let finished_early = decoded > last;
    if finished_early {
        // Everything wanted is decoded: the rest of the file is not needed.
        let _ = child.kill();
    }
    let output = child
        .wait_with_output()
        .map_err(|e| LeRobotError::new(path, format!("ffmpeg: {e}"), FFMPEG_FIX))?;
    if !finished_early {
        let stderr = String::from_utf8_lossy(&output.stderr);
        return Err(LeRobotError::new(
            path,
            format!(
                "holds {decoded} frames of {width}×{height}, but frame {last} is wanted{}",
                if stderr.trim().is_empty() {
                    String::new()
                } else {
                    format!(" (ffmpeg: {})", stderr.trim())
                }
            ),
            "copy the whole dataset folder (the video and the metadata disagree)",
        ));
    }
    Ok(frames)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn limited_range_bt601_maps_black_white_and_primaries() {
        let m = ColorModel::from_tags("", "tv");
        assert_eq!(m.rgb(16, 128, 128), [0, 0, 0]);
        assert_eq!(m.rgb(235, 128, 128), [255, 255, 255]);
        // BT.601 red: Y 81, Cb 90, Cr 240.
        let red = m.rgb(81, 90, 240);
        assert!(red[0] >= 253 && red[1] <= 2 && red[2] <= 2, "{red:?}");
        let full = ColorModel::from_tags("bt709", "pc");
        assert_eq!(full.rgb(0, 128, 128), [0, 0, 0]);
        assert_eq!(full.rgb(255, 128, 128), [255, 255, 255]);
        assert_eq!((full.kr, full.kb), (0.2126, 0.0722));
    }

    #[test]
    fn chroma_of_odd_sized_frames_covers_the_last_row_and_column() {
        // 3×3 luma, 2×2 chroma: the last column and row use the second chroma sample.
        let mut planes = vec![128u8; 9];
        planes.extend([128, 200, 128, 128]); // U
        planes.extend([128, 128, 128, 128]); // V
        let image = to_rgb(&planes, 3, 3, ColorModel::from_tags("", "pc"));
        assert_eq!(image.get(0, 0), [128, 128, 128]);
        assert!(image.get(2, 0)[2] > 200, "{:?}", image.get(2, 0));
        assert_eq!(image.get(2, 2), [128, 128, 128]);
    }
}
