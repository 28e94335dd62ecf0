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

    /// A flat plane at height `y`, `cells` × `cells` cells. Out-of-range arguments fall back to
    /// valid ones (see [`Heightmap::generated`]); a non-finite `y` to 0.
    pub fn flat(cells: u32, cell_size: f32, y: f32) -> Self {
        let y = if y.is_finite() { y } else { 0.0 };
        Self::generated(cells, cell_size, |_, _| y)
    }

    /// A plane tilted by `angle` (radians; non-finite: 0, else within ±89°) falling along +x,
    /// `cells` × `cells` cells (see [`Heightmap::generated`]).
    pub fn inclined(cells: u32, cell_size: f32, angle: f32) -> Self {
        let angle = if angle.is_finite() { angle.clamp(-89f32.to_radians(), 89f32.to_radians()) } else { 0.0 };
        let slope = angle.tan();
        let top = cells.clamp(1, Self::MAX_CELLS) as f32 * Self::valid_cell(cell_size) * slope;
        Self::generated(cells, cell_size, |x, _| top - x * slope)
    }

    /// The most cells along a side of a generated map ([`Heightmap::flat`],
    /// [`Heightmap::inclined`], procedural maps): 16384 (a 16385² grid of f32 is 1 GiB).
    pub const MAX_CELLS: u32 = 16384;

    /// `cell_size` if it is finite and > 0, else 1 m.
    pub(crate) fn valid_cell(cell_size: f32) -> f32 {
        if cell_size.is_finite() && cell_size > 0.0 { cell_size } else { 1.0 }
    }

    /// A square map of `cells` × `cells` cells (clamped to 1..=[`Heightmap::MAX_CELLS`]) of
    /// `cell_size` m (one of 1 m where it is not finite and > 0), the height at (x, z) metres
    /// from the corner given by `height`; a height that is not finite becomes 0.
    pub fn generated(cells: u32, cell_size: f32, height: impl Fn(f32, f32) -> f32) -> Self {
        let (cells, cell_size) = (cells.clamp(1, Self::MAX_CELLS), Self::valid_cell(cell_size));
        let n = cells + 1;
        let heights = (0..n * n)
            .map(|i| {
                let h = height((i % n) as f32 * cell_size, (i / n) as f32 * cell_size);
                if h.is_finite() { h } else { 0.0 }
            })
            .collect();
        // Every check of `new` holds by construction.
        Self { width: n, depth: n, cell_size, origin: Vec2::ZERO, heights }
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
