//! Outputs written atomically (see [`bevy_avalanche::atomic`]): a run killed at any moment
//! leaves each output as it was or as it is meant to be, never truncated; what it can leave is a
//! stray `.tmp*` file beside them.

use std::path::Path;

pub use bevy_avalanche::atomic::write;

/// Encodes `image` as PNG and writes it to `path` atomically.
pub fn write_png(path: &Path, image: &image::RgbImage) -> std::io::Result<()> {
    let mut png = std::io::Cursor::new(Vec::new());
    image.write_to(&mut png, image::ImageFormat::Png).map_err(std::io::Error::other)?;
    write(path, png.into_inner())
}
