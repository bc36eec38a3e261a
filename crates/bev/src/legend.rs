//! Colour rendering of BEV frames with the fixed legend of thesis Table 3.1.
//!
//! The colours are those of the thesis code (`carla_env/bev`, the renderer behind Table 3.1 and
//! Fig. 3.2), one per semantic class ([`color`]). A pixel takes the colour of the last set channel
//! in [`PAINT_ORDER`]: offroad first (it is the background: the exact complement of road), then
//! road, route lanes, other lanes, red/yellow lanes, green lanes, lane markings, vehicles, agent,
//! green lights, red/yellow lights and pedestrians on top — the thesis code's bottom-to-top order,
//! except that offroad is moved to the bottom (in the thesis code offroad meant "no other class",
//! so its place did not matter; here it is "not road", and vehicles or pedestrians standing off the
//! road must stay visible). Pixels with no set channel are black.

use std::path::Path;

use ::image::{ExtendedColorType, ImageEncoder, RgbImage, codecs::png::PngEncoder};

use crate::config::Channel;
use crate::error::{BevError, Result};
use crate::frame::BevFrame;
use crate::fsutil::write_atomic;

/// The legend colour (RGB) of a class.
pub fn color(channel: Channel) -> [u8; 3] {
    match channel {
        Channel::Road => [233, 185, 110],         // chocolate
        Channel::RouteLanes => [105, 105, 105],   // dim grey
        Channel::OtherLanes => [50, 50, 50],      // dark grey
        Channel::RedYellowLanes => [255, 0, 0],   // red
        Channel::GreenLanes => [0, 150, 0],       // dim green
        Channel::LaneMarkings => [255, 255, 255], // white
        Channel::Vehicles => [114, 159, 207],     // sky blue
        Channel::Agent => [138, 226, 52],         // chameleon
        Channel::GreenLights => [0, 255, 0],      // green
        Channel::RedYellowLights => [150, 0, 0],  // dim red
        Channel::Pedestrians => [252, 175, 62],   // orange
        Channel::Offroad => [148, 0, 211],        // dark violet
    }
}

/// The order in which classes are painted, bottom to top (see the module docs).
pub const PAINT_ORDER: [Channel; Channel::COUNT] = [
    Channel::Offroad,
    Channel::Road,
    Channel::RouteLanes,
    Channel::OtherLanes,
    Channel::RedYellowLanes,
    Channel::GreenLanes,
    Channel::LaneMarkings,
    Channel::Vehicles,
    Channel::Agent,
    Channel::GreenLights,
    Channel::RedYellowLights,
    Channel::Pedestrians,
];

/// Paints `frame` (frame channel `k` holding class `channels[k]`) into `out`, which must be
/// `W × H`; allocation-free, for timelapses rendered every step.
pub fn paint_into(frame: &BevFrame, channels: &[Channel], out: &mut RgbImage) -> Result<()> {
    if channels.len() != frame.channels() {
        return Err(BevError::ImageSize(format!(
            "{} channel classes for a {}-channel frame",
            channels.len(),
            frame.channels()
        )));
    }
    if out.width() as usize != frame.width() || out.height() as usize != frame.height() {
        return Err(BevError::ImageSize(format!(
            "image {}×{} for a {}×{} frame",
            out.width(),
            out.height(),
            frame.width(),
            frame.height()
        )));
    }
    let w = frame.width();
    let buf: &mut [u8] = out;
    buf.fill(0);
    for class in PAINT_ORDER {
        let Some(slot) = channels.iter().position(|&c| c == class) else {
            continue;
        };
        let rgb = color(class);
        for i in 0..frame.height() {
            for (k, &word) in frame.row_words(slot, i).iter().enumerate() {
                let mut bits = word;
                while bits != 0 {
                    let j = k * 64 + bits.trailing_zeros() as usize;
                    bits &= bits - 1;
                    let p = (i * w + j) * 3;
                    buf[p..p + 3].copy_from_slice(&rgb);
                }
            }
        }
    }
    Ok(())
}

/// `frame` as a colour image (`W × H`), frame channel `k` holding class `channels[k]`.
pub fn to_rgb(frame: &BevFrame, channels: &[Channel]) -> Result<RgbImage> {
    let mut img = RgbImage::new(frame.width() as u32, frame.height() as u32);
    paint_into(frame, channels, &mut img)?;
    Ok(img)
}

/// The longest side of an image the project writes (PNG, GIF), in pixels: at most 2^28 pixels,
/// 768 MiB as RGB, 1 GiB as RGBA.
pub const MAX_IMAGE_SIDE: u64 = 16_384;

/// `Err` when a side of a `width × height` image is longer than [`MAX_IMAGE_SIDE`]: checked
/// before the pixels are allocated, so a size from the command line or a file (`--scale 100000`,
/// `--max-side 1000000`) is an error naming it rather than an abort.
pub fn check_image_size(width: u64, height: u64) -> Result<()> {
    if width > MAX_IMAGE_SIDE || height > MAX_IMAGE_SIDE {
        return Err(BevError::ImageSize(format!(
            "{width}×{height} pixels: a side is longer than {MAX_IMAGE_SIDE}"
        )));
    }
    Ok(())
}

/// `img` enlarged `factor` times by pixel repetition (crisp pixels for figures).
pub fn upscale(img: &RgbImage, factor: u32) -> RgbImage {
    let f = factor.max(1);
    RgbImage::from_fn(img.width() * f, img.height() * f, |x, y| {
        *img.get_pixel(x / f, y / f)
    })
}

/// Writes `img` to `path` as PNG, atomically (temp file + rename).
pub fn save_png(img: &RgbImage, path: &Path) -> Result<()> {
    write_atomic(path, |w| {
        PngEncoder::new(w)
            .write_image(
                img.as_raw(),
                img.width(),
                img.height(),
                ExtendedColorType::Rgb8,
            )
            .map_err(|e| BevError::Image {
                path: path.to_path_buf(),
                reason: e.to_string(),
            })
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn colours_are_distinct_and_layering_follows_order() {
        let mut seen = std::collections::HashSet::new();
        for c in Channel::ALL {
            assert!(seen.insert(color(c)), "{:?} shares a colour", c);
        }
        let mut f = BevFrame::new(12, 2, 3);
        f.set(Channel::Road.index(), 0, 0, true);
        f.set(Channel::Vehicles.index(), 0, 0, true);
        f.set(Channel::Offroad.index(), 1, 1, true);
        f.set(Channel::Pedestrians.index(), 1, 1, true);
        f.set(Channel::Offroad.index(), 1, 2, true);
        let img = to_rgb(&f, &Channel::ALL).unwrap();
        assert_eq!(img.get_pixel(0, 0).0, color(Channel::Vehicles));
        assert_eq!(img.get_pixel(1, 1).0, color(Channel::Pedestrians));
        assert_eq!(img.get_pixel(2, 1).0, color(Channel::Offroad));
        assert_eq!(img.get_pixel(2, 0).0, [0, 0, 0]);
        assert!(to_rgb(&f, &Channel::ALL[..3]).is_err());
        let big = upscale(&img, 4);
        assert!(check_image_size(192 * 85, 192 * 85).is_ok());
        let e = check_image_size(192 * 100_000, 192 * 100_000)
            .unwrap_err()
            .to_string();
        assert!(e.contains("longer than 16384"), "{e}");
        assert!(check_image_size(16_384, 16_384).is_ok());
        assert!(check_image_size(1, 16_385).is_err());
        assert_eq!((big.width(), big.height()), (12, 8));
        assert_eq!(big.get_pixel(7, 5).0, color(Channel::Pedestrians));
    }

    #[test]
    fn subset_frames_use_class_colours() {
        let mut f = BevFrame::new(2, 1, 2);
        f.set(0, 0, 0, true);
        f.set(1, 0, 1, true);
        let img = to_rgb(&f, &[Channel::Agent, Channel::Road]).unwrap();
        assert_eq!(img.get_pixel(0, 0).0, color(Channel::Agent));
        assert_eq!(img.get_pixel(1, 0).0, color(Channel::Road));
    }

    #[test]
    fn png_is_written() {
        let dir = std::env::temp_dir().join(format!("tarmac-bev-png-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("f.png");
        let img = to_rgb(&BevFrame::new(12, 8, 8), &Channel::ALL).unwrap();
        save_png(&img, &path).unwrap();
        let back = ::image::open(&path).unwrap().to_rgb8();
        assert_eq!(back, img);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
