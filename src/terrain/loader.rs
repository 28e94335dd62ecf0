//! Bevy asset loader for heightmaps: `.asc` (ESRI ASCII grid) and `.png` (16-bit grayscale).
//!
//! PNG shares its extension with Bevy's image loader; load it typed
//! (`asset_server.load::<Heightmap>("mountain.png")`) and Bevy picks this loader by asset type.

use bevy::asset::{AssetLoader, LoadContext, io::Reader};
use bevy::prelude::*;
use serde::{Deserialize, Serialize};

use super::asc::parse_asc;
use super::heightmap::{Heightmap, HeightmapError};
use super::png::parse_png;

/// Loader settings; the PNG fields are ignored for `.asc`, which carries its own cell size.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct HeightmapSettings {
    /// Cell size of a PNG heightmap in metres.
    pub cell_size: f32,
    /// Height of black in a PNG (m).
    pub min_height: f32,
    /// Height of white in a PNG (m).
    pub max_height: f32,
    /// Multiplies every height after reading (vertical exaggeration; 1 keeps the file's scale).
    pub vertical_scale: f32,
}

impl Default for HeightmapSettings {
    fn default() -> Self {
        Self { cell_size: 1.0, min_height: 0.0, max_height: 100.0, vertical_scale: 1.0 }
    }
}

/// Reads `.asc` and 16-bit `.png` heightmaps into [`Heightmap`] assets.
#[derive(Default, TypePath)]
pub struct HeightmapLoader;

impl AssetLoader for HeightmapLoader {
    type Asset = Heightmap;
    type Settings = HeightmapSettings;
    type Error = HeightmapError;

    async fn load(&self, reader: &mut dyn Reader, settings: &HeightmapSettings, load_context: &mut LoadContext<'_>) -> Result<Heightmap, HeightmapError> {
        let mut bytes = Vec::new();
        reader.read_to_end(&mut bytes).await?;
        let is_asc = load_context.path().path().extension().is_some_and(|e| e.eq_ignore_ascii_case("asc"));
        let mut map = if is_asc {
            let text = std::str::from_utf8(&bytes).map_err(|e| HeightmapError::Asc { line: 0, message: format!("not text: {e}") })?;
            parse_asc(text)?.1
        } else {
            parse_png(&bytes, settings.cell_size, settings.min_height, settings.max_height)?
        };
        let scale = settings.vertical_scale;
        map.heights.iter_mut().for_each(|h| *h *= scale);
        Heightmap::new(map.width, map.depth, map.cell_size, map.origin, map.heights)
    }

    fn extensions(&self) -> &[&str] {
        &["asc", "png"]
    }
}
