//! The ice scene's terrain: a snow slope above a flat ledge that ends in a cliff, a steep slope
//! below it and a flat run-out (all falling along +z), with fractal relief off the ledge.

use bevy::prelude::*;
use fastnoise_lite::{FastNoiseLite, FractalType, NoiseType};

use crate::terrain::Heightmap;

/// Parameters of [`IceCliff::build`] (metres).
#[derive(Reflect, Clone, Copy, Debug, PartialEq)]
pub struct IceCliff {
    /// Cells along x and z (1 m each).
    pub cells: UVec2,
    /// Height of the flat ledge.
    pub ledge_height: f32,
    /// z of the ledge's back (where the upper slope ends) and of the cliff edge.
    pub ledge: Vec2,
    /// Drop of the cliff face.
    pub cliff_drop: f32,
    /// Slope of the upper slope and of the slope below the cliff (degrees).
    pub slope_deg: f32,
    /// Noise seed.
    pub seed: i32,
}

impl Default for IceCliff {
    fn default() -> Self {
        Self { cells: UVec2::new(160, 224), ledge_height: 70.0, ledge: Vec2::new(58.0, 80.0), cliff_drop: 18.0, slope_deg: 27.0, seed: 3 }
    }
}

impl IceCliff {
    /// Height of the ledge surface (it is exactly flat).
    pub fn ledge_y(&self) -> f32 {
        self.ledge_height
    }

    fn height_at(&self, noise: &FastNoiseLite, x: f32, z: f32) -> f32 {
        let t = self.slope_deg.to_radians().tan();
        let (back, edge) = (self.ledge.x, self.ledge.y);
        let base = if z < back {
            self.ledge_height + (back - z) * t
        } else if z <= edge {
            return self.ledge_height;
        } else {
            // A 2 m cliff face, then the lower slope into a flat run-out.
            let face = ((z - edge) / 2.0).min(1.0) * self.cliff_drop;
            let below = (z - edge - 2.0).max(0.0);
            (self.ledge_height - face - below * t).max(0.0)
        };
        // Relief and a channel fade in away from the ledge, so its edges meet the slopes.
        let away = ((back - z).max(z - edge - 2.0) / 8.0).clamp(0.0, 1.0);
        let channel = -6.0 * (-((x / self.cells.x as f32 - 0.5) / 0.18).powi(2)).exp() * (z > edge) as u8 as f32;
        (base + away * (channel + 1.5 * noise.get_noise_2d(x * 0.03, z * 0.03))).max(0.0)
    }

    /// The heightmap.
    pub fn build(&self) -> Heightmap {
        let mut noise = FastNoiseLite::with_seed(self.seed);
        noise.set_noise_type(Some(NoiseType::OpenSimplex2));
        noise.set_fractal_type(Some(FractalType::FBm));
        noise.set_fractal_octaves(Some(4));
        // Out-of-range fields fall back as in `Heightmap::generated`.
        let cells = self.cells.clamp(UVec2::ONE, UVec2::splat(Heightmap::MAX_CELLS));
        let (w, d) = (cells.x + 1, cells.y + 1);
        let heights = (0..w * d)
            .map(|i| {
                let h = self.height_at(&noise, (i % w) as f32, (i / w) as f32);
                if h.is_finite() { h } else { 0.0 }
            })
            .collect();
        Heightmap { width: w, depth: d, cell_size: 1.0, origin: Vec2::ZERO, heights }
    }
}
