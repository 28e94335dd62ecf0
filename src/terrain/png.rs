//! 16-bit grayscale PNG heightmaps (8-bit images are accepted and widened).

use bevy::math::Vec2;

use super::heightmap::{Heightmap, HeightmapError};

/// Decodes a PNG; black maps to `min_height`, full white to `max_height` (metres).
pub fn parse_png(bytes: &[u8], cell_size: f32, min_height: f32, max_height: f32) -> Result<Heightmap, HeightmapError> {
    if !(min_height.is_finite() && max_height.is_finite()) {
        return Err(HeightmapError::Png(format!("height range {min_height}..{max_height} is not finite")));
    }
    let image = image::load_from_memory_with_format(bytes, image::ImageFormat::Png).map_err(|e| HeightmapError::Png(e.to_string()))?.into_luma16();
    let (w, d) = image.dimensions();
    let span = max_height - min_height;
    let heights = image.into_raw().into_iter().map(|v| min_height + span * (v as f32 / 65535.0)).collect();
    Heightmap::new(w, d, cell_size, Vec2::ZERO, heights)
}
