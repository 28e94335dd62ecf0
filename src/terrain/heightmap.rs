//! Heightmaps: a regular grid of height samples, from ESRI ASCII grids, 16-bit PNGs or the
//! procedural mountain.

use bevy::prelude::*;

/// A regular grid of heights. Sample `(ix, iz)` sits at world
/// `(origin.x + ix·cell_size, heights[iz·width + ix], origin.y + iz·cell_size)`.
///
/// Invariants (checked by [`Heightmap::new`]): `width, depth ≥ 2`, `heights.len() == width·depth`,
/// every height finite or NaN, at least one finite, `cell_size > 0`. A NaN sample has no data
/// (an `.asc` file's NODATA): the triangles touching it are no terrain, particles that reach them
/// leave the domain, and the mesh has a hole there.
#[derive(Asset, TypePath, Clone, Debug, PartialEq)]
pub struct Heightmap {
    /// Samples along x.
    pub width: u32,
    /// Samples along z.
    pub depth: u32,
    /// Spacing of the samples (m).
    pub cell_size: f32,
    /// World (x, z) of sample (0, 0), in metres.
    pub origin: Vec2,
    /// Heights (m), x fastest; NaN marks NODATA ("no terrain").
    pub heights: Vec<f32>,
}

/// Why a heightmap could not be made or read.
#[derive(Debug, thiserror::Error)]
pub enum HeightmapError {
    /// Fewer than 2 × 2 samples.
    #[error("heightmap is {width} × {depth} samples; at least 2 × 2 are needed")]
    TooSmall {
        /// Samples along x.
        width: u32,
        /// Samples along z.
        depth: u32,
    },
    /// The number of heights does not match the size.
    #[error("heightmap has {got} samples, expected {width} × {depth} = {}", width * depth)]
    WrongCount {
        /// Samples along x.
        width: u32,
        /// Samples along z.
        depth: u32,
        /// Heights given.
        got: usize,
    },
    /// An infinite height.
    #[error("height at sample ({ix}, {iz}) is {value}, not a finite number")]
    NonFinite {
        /// Sample column.
        ix: u32,
        /// Sample row.
        iz: u32,
        /// The height.
        value: f32,
    },
    /// Every sample is NODATA.
    #[error("heightmap has no data: every sample is NODATA")]
    NoData,
    /// The cell size is not finite and positive.
    #[error("cell size {0} must be finite and > 0")]
    BadCellSize(f32),
    /// An ESRI ASCII grid that does not parse.
    #[error("ESRI ASCII grid, line {line}: {message}")]
    Asc {
        /// Line of the file (1-based; 0: the whole file).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A PNG that does not decode as a 16-bit grayscale heightmap.
    #[error("PNG heightmap: {0}")]
    Png(String),
    /// The file could not be read.
    #[error("reading heightmap: {0}")]
    Io(#[from] std::io::Error),
}

impl Heightmap {
    /// A heightmap of `width` × `depth` samples `cell_size` apart, checked.
    pub fn new(width: u32, depth: u32, cell_size: f32, origin: Vec2, heights: Vec<f32>) -> Result<Self, HeightmapError> {
        if width < 2 || depth < 2 {
            return Err(HeightmapError::TooSmall { width, depth });
        }
        if heights.len() != width as usize * depth as usize {
            return Err(HeightmapError::WrongCount { width, depth, got: heights.len() });
        }
        if !(cell_size.is_finite() && cell_size > 0.0) {
            return Err(HeightmapError::BadCellSize(cell_size));
        }
        if heights.iter().all(|h| h.is_nan()) {
            return Err(HeightmapError::NoData);
        }
        if let Some(i) = heights.iter().position(|h| h.is_infinite()) {
            let (ix, iz) = (i as u32 % width, i as u32 / width);
            return Err(HeightmapError::NonFinite { ix, iz, value: heights[i] });
        }
        Ok(Self { width, depth, cell_size, origin, heights })
    }

    /// A flat plane at height `y`, `cells` × `cells` cells.
    pub fn flat(cells: u32, cell_size: f32, y: f32) -> Self {
        let n = cells + 1;
        Self::new(n, n, cell_size, Vec2::ZERO, vec![y; (n * n) as usize]).expect("valid flat map")
    }

    /// A plane tilted by `angle` (radians) falling along +x, `cells` × `cells` cells.
    pub fn inclined(cells: u32, cell_size: f32, angle: f32) -> Self {
        let n = cells + 1;
        let top = cells as f32 * cell_size * angle.tan();
        let heights = (0..n * n).map(|i| top - (i % n) as f32 * cell_size * angle.tan()).collect();
        Self::new(n, n, cell_size, Vec2::ZERO, heights).expect("valid inclined map")
    }

    /// The height of sample (ix, iz) (m; NaN where NODATA).
    #[inline]
    pub fn sample(&self, ix: u32, iz: u32) -> f32 {
        self.heights[(iz * self.width + ix) as usize]
    }

    /// World-space extent (x, z) of the map.
    pub fn size(&self) -> Vec2 {
        Vec2::new((self.width - 1) as f32, (self.depth - 1) as f32) * self.cell_size
    }

    /// Whether sample (ix, iz) has no data.
    #[inline]
    pub fn is_hole(&self, ix: u32, iz: u32) -> bool {
        self.sample(ix, iz).is_nan()
    }

    /// Lowest and highest sample with data.
    pub fn height_range(&self) -> (f32, f32) {
        self.heights.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &h| (lo.min(h), hi.max(h)))
    }
}
