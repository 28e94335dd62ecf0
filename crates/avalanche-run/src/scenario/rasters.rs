//! The result rasters on the DEM's grid, binned from the particles by their footprint.
//!
//! A particle stands for a volume V of snow (its mass over the released density) spread over a
//! square footprint of side s, its release lattice's spacing (`release_spacing`), so a released
//! slab's footprints tile the ground. A cell (the square of side c about a DEM sample) receives
//! V times the share of the footprint it covers; its thickness is that volume over c², times the
//! cosine of the slope (slope-normal, as avalanche models report it). A slab of slope-normal
//! depth D thus maps back to D whatever c is, finer or coarser than the particles.

use bevy::math::{Vec2, Vec3};

use bevy_avalanche::sim::layout::Particle;
use bevy_avalanche::sim::spawn::release_spacing;
use bevy_avalanche::terrain::{Heightmap, TerrainPlanes};

/// A raster grid matching a heightmap's samples, with the slope's cosine at each.
pub struct RasterGrid {
    pub origin: Vec2,
    pub cell: f32,
    pub width: u32,
    pub depth: u32,
    /// cos θ of the terrain at each sample (NaN over holes).
    pub cos_slope: Vec<f32>,
}

impl RasterGrid {
    pub fn new(map: &Heightmap, planes: &TerrainPlanes) -> Self {
        let cos_slope = (0..map.width * map.depth)
            .map(|i| {
                let p = map.origin + Vec2::new((i % map.width) as f32, (i / map.width) as f32) * map.cell_size;
                if map.heights[i as usize].is_nan() { f32::NAN } else { planes.plane_at(p.x, p.y).map_or(1.0, |n| n.y) }
            })
            .collect();
        Self { origin: map.origin, cell: map.cell_size, width: map.width, depth: map.depth, cos_slope }
    }

    pub fn len(&self) -> usize {
        (self.width * self.depth) as usize
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Calls `visit(cell, share)` for every cell the square of `side` about `p` overlaps, with
    /// the share of the square's area that lies in it.
    pub fn footprint(&self, p: Vec2, side: f32, mut visit: impl FnMut(usize, f32)) {
        let (c, half) = (self.cell, 0.5 * side);
        // Cell (ix, iz) spans origin + (ix ± ½)·c.
        let lo = ((p - half - self.origin) / c + 0.5).floor().max(Vec2::ZERO);
        let hi = ((p + half - self.origin) / c + 0.5).floor().min(Vec2::new(self.width as f32 - 1.0, self.depth as f32 - 1.0));
        if !(lo.x <= hi.x && lo.y <= hi.y) {
            return;
        }
        let area = side * side;
        for iz in lo.y as u32..=hi.y as u32 {
            let z0 = self.origin.y + (iz as f32 - 0.5) * c;
            let dz = (p.y + half).min(z0 + c) - (p.y - half).max(z0);
            for ix in lo.x as u32..=hi.x as u32 {
                let x0 = self.origin.x + (ix as f32 - 0.5) * c;
                let dx = (p.x + half).min(x0 + c) - (p.x - half).max(x0);
                if dx > 0.0 && dz > 0.0 {
                    visit((iz * self.width + ix) as usize, dx * dz / area);
                }
            }
        }
    }

    /// Slope-normal thickness (m) of `particles` (volume = mass / `density`); NaN over holes.
    pub fn thickness<'a>(&self, particles: impl Iterator<Item = &'a Particle>, density: f32) -> Vec<f32> {
        let mut volume = vec![0.0f32; self.len()];
        for p in particles {
            let v = p.mass() / density;
            self.footprint(xz(p.position()), release_spacing(p.radius()), |i, share| volume[i] += v * share);
        }
        let area = self.cell * self.cell;
        volume.iter().zip(&self.cos_slope).map(|(v, cos)| v / area * cos).collect()
    }

    /// The magnitude of each cell's mean velocity (m/s), the particles weighted by the mass
    /// their footprints put there: the depth-averaged speed models report. 0 where none.
    pub fn speed<'a>(&self, particles: impl Iterator<Item = &'a Particle>) -> Vec<f32> {
        self.weighted_mean(particles.map(|p| (p, p.velocity()))).into_iter().map(|v| v.map_or(0.0, Vec3::length)).collect()
    }

    /// Each cell's mean of a per-particle value, the particles weighted by the mass their
    /// footprints put there; 0 where none.
    pub fn mean<'a>(&self, items: impl Iterator<Item = (&'a Particle, f32)>) -> Vec<f32> {
        self.weighted_mean(items).into_iter().map(|v| v.unwrap_or(0.0)).collect()
    }

    /// Each cell's footprint- and mass-weighted mean of a per-particle value; `None` where no
    /// footprint reaches.
    fn weighted_mean<'a, T>(&self, items: impl Iterator<Item = (&'a Particle, T)>) -> Vec<Option<T>>
    where
        T: Copy + Default + std::ops::Add<Output = T> + std::ops::Mul<f32, Output = T>,
    {
        let mut sums = vec![(T::default(), 0.0f32); self.len()];
        for (p, value) in items {
            let m = p.mass();
            self.footprint(xz(p.position()), release_spacing(p.radius()), |i, share| {
                sums[i].0 = sums[i].0 + value * (m * share);
                sums[i].1 += m * share;
            });
        }
        sums.into_iter().map(|(vm, m)| (m > 0.0).then(|| vm * (1.0 / m))).collect()
    }
}

/// Each particle's travel angle γ = atan((z₀ − z) / s) (degrees), with z₀ its release height and
/// s the horizontal length of its path so far, followed through the run by its tag (the
/// particle's index in the release).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct TravelAngles {
    start_height: Vec<f32>,
    /// Where each particle was at the last update (x, z).
    last: Vec<[f32; 2]>,
    path: Vec<f32>,
}

impl TravelAngles {
    pub fn new(released: &[Particle]) -> Self {
        Self {
            start_height: released.iter().map(|p| p.position().y).collect(),
            last: released.iter().map(|p| xz(p.position()).to_array()).collect(),
            path: vec![0.0; released.len()],
        }
    }

    /// How many particles are followed (None if its parts disagree, as in a damaged file).
    pub fn followed(&self) -> Option<usize> {
        let n = self.start_height.len();
        (self.last.len() == n && self.path.len() == n).then_some(n)
    }

    /// Advances every live particle's path to where it is now and returns its γ (None before it
    /// has moved).
    pub fn update<'a>(&mut self, particles: &'a [Particle], tags: &[u32]) -> Vec<(&'a Particle, f32)> {
        let mut out = Vec::new();
        for (p, &t) in particles.iter().zip(tags) {
            let t = t as usize;
            if !p.is_alive() || t >= self.path.len() {
                continue;
            }
            let here = xz(p.position());
            self.path[t] += here.distance(Vec2::from_array(self.last[t]));
            self.last[t] = here.to_array();
            if self.path[t] > 1e-3 {
                out.push((p, (self.start_height[t] - p.position().y).atan2(self.path[t]).to_degrees()));
            }
        }
        out
    }
}

fn xz(p: Vec3) -> Vec2 {
    Vec2::new(p.x, p.z)
}

/// Peak pressure (kPa) from a peak speed (m/s): ρ·v² with ρ the snow's density (kg/m³).
pub fn pressure_kpa(density: f32, speed: f32) -> f32 {
    density * speed * speed / 1000.0
}

/// Raises each `peak` to `value` where that is higher.
pub fn raise(peak: &mut [f32], value: &[f32]) {
    for (p, v) in peak.iter_mut().zip(value) {
        if *v > *p {
            *p = *v;
        }
    }
}
