//! A seeded procedural snowy mountain: a slope falling along +z into a flat run-out, a valley
//! that channels the flow, and fractal noise for relief.

use bevy::prelude::*;
use fastnoise_lite::{FastNoiseLite, FractalType, NoiseType};
use rayon::prelude::*;

use super::heightmap::Heightmap;

/// Parameters of [`ProceduralMountain::build`].
#[derive(Reflect, Clone, Copy, Debug, PartialEq)]
pub struct ProceduralMountain {
    /// Cells along x and z.
    pub cells: u32,
    /// Cell size in metres.
    pub cell_size: f32,
    /// Summit height above the run-out, in metres.
    pub height: f32,
    /// Noise seed.
    pub seed: i32,
}

impl Default for ProceduralMountain {
    fn default() -> Self {
        Self { cells: 256, cell_size: 1.0, height: 90.0, seed: 7 }
    }
}

fn smoothstep(e0: f32, e1: f32, x: f32) -> f32 {
    let t = ((x - e0) / (e1 - e0)).clamp(0.0, 1.0);
    t * t * (3.0 - 2.0 * t)
}

impl ProceduralMountain {
    /// Height at normalised map coordinates `u = x/size`, `v = z/size` (both 0..1).
    fn height_at(&self, noise: &FastNoiseLite, u: f32, v: f32) -> f32 {
        let slope = (1.0 - smoothstep(0.05, 0.8, v)).powf(1.3);
        let valley = (-((u - 0.5) / 0.2).powi(2)).exp() * (1.0 - v);
        let relief = noise.get_noise_2d(u * 6.0, v * 6.0);
        self.height * (slope - 0.12 * valley + 0.035 * relief * (0.3 + slope))
    }

    /// Builds the heightmap, rows in parallel. Out-of-range fields fall back to valid values
    /// ([`Heightmap::generated`]'s: cells within 1..=[`Heightmap::MAX_CELLS`], a cell of 1 m, a
    /// non-finite height 0).
    pub fn build(&self) -> Heightmap {
        let height = if self.height.is_finite() { self.height } else { 0.0 };
        let this = Self { height, ..*self };
        let n = self.cells.clamp(1, Heightmap::MAX_CELLS) + 1;
        let mut noise = FastNoiseLite::with_seed(self.seed);
        noise.set_noise_type(Some(NoiseType::OpenSimplex2));
        noise.set_fractal_type(Some(FractalType::FBm));
        noise.set_fractal_octaves(Some(5));
        noise.set_frequency(Some(1.0));
        let inv = 1.0 / (n - 1) as f32;
        let mut heights = vec![0.0; (n * n) as usize];
        heights.par_chunks_mut(n as usize).enumerate().for_each(|(iz, row)| {
            for (ix, h) in row.iter_mut().enumerate() {
                *h = this.height_at(&noise, ix as f32 * inv, iz as f32 * inv);
            }
        });
        Heightmap { width: n, depth: n, cell_size: Heightmap::valid_cell(self.cell_size), origin: Vec2::ZERO, heights }
    }
}
