//! Release zones: where and how much snow is released onto the terrain.

use bevy::prelude::*;
use std::f32::consts::PI;

use super::layout::Particle;
use crate::terrain::TerrainPlanes;

/// Default snow density (kg/m³): dense flowing snow.
pub const DEFAULT_DENSITY: f32 = 300.0;

/// Mass of a spherical particle (kg).
pub fn particle_mass(radius: f32, density: f32) -> f32 {
    density * 4.0 / 3.0 * PI * radius.powi(3)
}

/// Spacing of a release lattice's columns and layers for particles of `radius` (m).
pub fn release_spacing(radius: f32) -> f32 {
    2.0 * radius * 1.001
}

/// Mass (kg) of a released particle of `radius` in a slab whose depth is a whole number of
/// diameters: its share `spacing² · 2r` of the slab's volume times the density.
pub fn slab_particle_mass(radius: f32, density: f32) -> f32 {
    density * release_spacing(radius).powi(2) * 2.0 * radius
}

/// Outline of a release zone in world (x, z).
#[derive(Reflect, Clone, Debug, PartialEq)]
pub enum ReleaseShape {
    /// An axis-aligned rectangle.
    Rect {
        /// Centre (m, x and z).
        center: Vec2,
        /// Half its size (m).
        half_size: Vec2,
    },
    /// A simple polygon (either winding).
    Polygon(Vec<Vec2>),
    /// The samples of a grid that are set: sample (ix, iz) at `origin + (ix, iz)·cell`, row-major.
    Mask {
        /// World (x, z) of sample (0, 0) (m).
        origin: Vec2,
        /// Sample spacing (m).
        cell: f32,
        /// Samples per row.
        width: u32,
        /// Whether each sample is in the zone, row-major.
        set: std::sync::Arc<Vec<bool>>,
    },
}

/// The corners of the rectangle of `half_size` about `center`, counter-clockwise from the lowest.
pub(crate) fn rect_corners(center: Vec2, half_size: Vec2) -> [Vec2; 4] {
    let h = half_size.abs();
    [-h, Vec2::new(h.x, -h.y), h, Vec2::new(-h.x, h.y)].map(|c| center + c)
}

impl ReleaseShape {
    /// The positions of a mask's set samples (nothing for other shapes).
    pub(crate) fn set_samples(&self) -> impl Iterator<Item = Vec2> + '_ {
        let mask = match self {
            Self::Mask { origin, cell, width, set } => Some((*origin, *cell, (*width).max(1), set)),
            _ => None,
        };
        mask.into_iter().flat_map(|(origin, cell, w, set)| {
            set.iter().enumerate().filter(|(_, s)| **s).map(move |(i, _)| origin + Vec2::new((i as u32 % w) as f32, (i as u32 / w) as f32) * cell)
        })
    }

    fn bounds(&self) -> (Vec2, Vec2) {
        match self {
            Self::Rect { center, half_size } => (*center - half_size.abs(), *center + half_size.abs()),
            Self::Polygon(points) => points.iter().fold((Vec2::INFINITY, Vec2::NEG_INFINITY), |(lo, hi), p| (lo.min(*p), hi.max(*p))),
            Self::Mask { origin, cell, width, set } => {
                let rows = set.len() as u32 / width.max(&1);
                (*origin, *origin + Vec2::new((*width - 1) as f32, rows.saturating_sub(1) as f32) * *cell)
            }
        }
    }

    /// Area (m²) of the part of the shape inside the box `lo..hi`: a rectangle's intersection, a
    /// polygon clipped to the box (Sutherland–Hodgman, exact for any simple polygon) by the shoelace
    /// formula, or a mask's set samples inside the box, each standing for one cell².
    pub fn area_within(&self, lo: Vec2, hi: Vec2) -> f32 {
        match self {
            Self::Rect { center, half_size } => {
                let (a, b) = ((*center - half_size.abs()).max(lo), (*center + half_size.abs()).min(hi));
                (b - a).max(Vec2::ZERO).element_product()
            }
            Self::Polygon(points) => {
                let mut poly = points.clone();
                // Keep the side of each box edge where `inside` holds; cut edges that cross it.
                let sides: [fn(Vec2, Vec2, Vec2) -> f32; 4] = [|p, lo, _| p.x - lo.x, |p, _, hi| hi.x - p.x, |p, lo, _| p.y - lo.y, |p, _, hi| hi.y - p.y];
                for side in sides {
                    let f = |p: Vec2| side(p, lo, hi);
                    let mut out = Vec::with_capacity(poly.len() + 4);
                    for (i, &a) in poly.iter().enumerate() {
                        let b = poly[(i + 1) % poly.len()];
                        let (fa, fb) = (f(a), f(b));
                        if fa >= 0.0 {
                            out.push(a);
                        }
                        if (fa >= 0.0) != (fb >= 0.0) {
                            out.push(a + (b - a) * (fa / (fa - fb)));
                        }
                    }
                    poly = out;
                    if poly.is_empty() {
                        return 0.0;
                    }
                }
                let twice: f32 = poly.iter().enumerate().map(|(i, a)| a.perp_dot(poly[(i + 1) % poly.len()])).sum();
                0.5 * twice.abs()
            }
            Self::Mask { cell, .. } => self.set_samples().filter(|p| p.cmpge(lo).all() && p.cmple(hi).all()).count() as f32 * cell * cell,
        }
    }

    /// This outline placed by `place` (local (x, z) → world), as a shape in world coordinates
    /// where that is one: an unrotated one moved, a rotated rectangle or polygon as a polygon;
    /// `None` for a rotated mask (its samples stay on their own grid, see [`ReleaseShape::area_placed`]).
    fn placed(&self, place: Isometry2d) -> Option<Self> {
        let moved = place.rotation == Rot2::IDENTITY;
        Some(match self {
            Self::Rect { center, half_size } if moved => Self::Rect { center: place.transform_point(*center), half_size: *half_size },
            Self::Rect { center, half_size } => Self::Polygon(rect_corners(*center, *half_size).map(|c| place.transform_point(c)).to_vec()),
            Self::Polygon(points) => Self::Polygon(points.iter().map(|p| place.transform_point(*p)).collect()),
            Self::Mask { origin, cell, width, set } if moved => {
                Self::Mask { origin: place.transform_point(*origin), cell: *cell, width: *width, set: set.clone() }
            }
            Self::Mask { .. } => return None,
        })
    }

    /// World bounds of the outline placed by `place`.
    fn bounds_placed(&self, place: Isometry2d) -> (Vec2, Vec2) {
        let (lo, hi) = self.bounds();
        [lo, Vec2::new(hi.x, lo.y), hi, Vec2::new(lo.x, hi.y)]
            .map(|c| place.transform_point(c))
            .iter()
            .fold((Vec2::INFINITY, Vec2::NEG_INFINITY), |(a, b), p| (a.min(*p), b.max(*p)))
    }

    /// Area (m²) of the outline placed by `place` inside the world box `lo..hi` (as
    /// [`ReleaseShape::area_within`]; a rotated mask counts its set samples whose placed position
    /// lies in the box).
    pub fn area_placed(&self, place: Isometry2d, lo: Vec2, hi: Vec2) -> f32 {
        if let Some(shape) = self.placed(place) {
            return shape.area_within(lo, hi);
        }
        let Self::Mask { cell, .. } = self else { unreachable!("only a rotated mask has no placed shape") };
        let inside = self.set_samples().map(|p| place.transform_point(p)).filter(|p| p.cmpge(lo).all() && p.cmple(hi).all());
        inside.count() as f32 * cell * cell
    }

    /// Horizontal distance (m) from `p` to the outline: 0 inside; to a mask, to its nearest set
    /// sample less half a cell.
    pub fn distance(&self, p: Vec2) -> f32 {
        if self.contains(p) {
            return 0.0;
        }
        match self {
            Self::Rect { center, half_size } => ((p - *center).abs() - half_size.abs()).max(Vec2::ZERO).length(),
            Self::Polygon(points) => (0..points.len())
                .map(|i| {
                    let (a, b) = (points[i], points[(i + 1) % points.len()]);
                    let t = ((p - a).dot(b - a) / (b - a).length_squared().max(f32::MIN_POSITIVE)).clamp(0.0, 1.0);
                    p.distance(a + (b - a) * t)
                })
                .fold(f32::INFINITY, f32::min),
            Self::Mask { cell, .. } => (self.set_samples().map(|s| p.distance(s)).fold(f32::INFINITY, f32::min) - 0.5 * cell).max(0.0),
        }
    }

    /// Even-odd point-in-polygon test.
    pub fn contains(&self, p: Vec2) -> bool {
        match self {
            Self::Rect { center, half_size } => ((p - *center).abs() - half_size.abs()).max_element() <= 0.0,
            Self::Polygon(points) => {
                let mut inside = false;
                for (i, a) in points.iter().enumerate() {
                    let b = points[(i + 1) % points.len()];
                    if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) * (b.x - a.x) / (b.y - a.y) {
                        inside = !inside;
                    }
                }
                inside
            }
            Self::Mask { origin, cell, width, set } => {
                let f = ((p - *origin) / *cell).round();
                let rows = set.len() as u32 / width.max(&1);
                f.x >= 0.0 && f.y >= 0.0 && (f.x as u32) < *width && (f.y as u32) < rows && set[(f.y as u32 * width + f.x as u32) as usize]
            }
        }
    }
}

/// A slab of snow laid on the terrain as a lattice of particles, released once (at spawn, or when
/// triggered if [`crate::sim::trigger::Armed`]).
///
/// The outline is in the entity's local (x, z): its `Transform` moves it and turns it about the
/// vertical ([`zone_placement`]); its height, pitch and roll are ignored (the snow lies on the
/// terrain). Without a `Transform` the outline is in world (x, z).
#[derive(Component, Reflect, Clone, Debug, PartialEq)]
pub struct ReleaseZone {
    /// Its outline, in the entity's local (x, z).
    pub shape: ReleaseShape,
    /// Slab thickness (m), measured as `depth_axis` says: by default normal to the slope (as
    /// avalanche work and AvaFrame's `relTh` measure it), so that over ground of slope θ the snow
    /// stands depth/cos θ high.
    pub depth: f32,
    /// How `depth` is measured.
    pub depth_axis: DepthAxis,
    /// Particle radius (m); at most `SimConfig::max_radius`.
    pub radius: f32,
    /// Snow density (kg/m³).
    pub density: f32,
    /// Initial velocity (m/s).
    pub velocity: Vec3,
}

/// The direction a release thickness is measured in.
#[derive(Reflect, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum DepthAxis {
    /// Normal to the slope (avalanche practice).
    #[default]
    SlopeNormal,
    /// Vertically: the snow stands `depth` high whatever the slope.
    Vertical,
}

impl ReleaseZone {
    /// A rectangle of `half_size` about `center` (m), `depth` thick (m, slope-normal).
    pub fn rect(center: Vec2, half_size: Vec2, depth: f32) -> Self {
        Self {
            shape: ReleaseShape::Rect { center, half_size },
            depth,
            depth_axis: DepthAxis::SlopeNormal,
            radius: 0.5,
            density: DEFAULT_DENSITY,
            velocity: Vec3::ZERO,
        }
    }

    /// The slab's vertical height (m) over ground whose normal has vertical component `ny`.
    pub fn height_over(&self, ny: f32) -> f32 {
        match self.depth_axis {
            DepthAxis::SlopeNormal => self.depth / ny,
            DepthAxis::Vertical => self.depth,
        }
    }
}

/// Where a zone's `GlobalTransform` puts its outline: local (x, z) → world (x, z), by the
/// translation's (x, z) and the turn about +Y (a yaw of a turns local +x towards world −z).
pub fn zone_placement(transform: Option<&GlobalTransform>) -> Isometry2d {
    let Some(t) = transform else { return Isometry2d::IDENTITY };
    let (_, rotation, translation) = t.to_scale_rotation_translation();
    let (yaw, _, _) = rotation.to_euler(EulerRot::YXZ);
    Isometry2d::new(Vec2::new(translation.x, translation.z), Rot2::radians(-yaw))
}

/// A release zone as the systems read it: its entity, whether it has released, whether it waits
/// for a trigger, and where its transform puts it.
pub type ZoneState = (Entity, &'static ReleaseZone, Has<Released>, Has<crate::sim::trigger::Armed>, Option<&'static GlobalTransform>);

/// Marks a zone whose snow has been released.
#[derive(Component, Clone, Copy, Debug)]
pub struct Released {
    /// Particles it released.
    pub particles: u32,
}

/// Why a release zone produced no particles.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReleaseError {
    /// The particle radius is not valid for the grid.
    #[error("radius {0} m must be finite, > 0 and at most the grid's max radius {1} m")]
    BadRadius(f32, f32),
    /// The snow density is not valid.
    #[error("density {0} kg/m³ must be finite and > 0")]
    BadDensity(f32),
    /// The release depth is not valid.
    #[error("depth {0} m must be finite and > 0")]
    BadDepth(f32),
    /// Nothing to release.
    #[error("the zone has zero area or lies entirely off the terrain")]
    Empty,
    /// More particles than the free capacity.
    #[error("the zone would release {0} particles; only {1} fit")]
    TooMany(u64, u64),
}

/// Lays the zone's particles: columns 2r apart inside the shape, each `max(1, round(h / 2r))`
/// layers 2r apart where h is the slab's vertical height there ([`ReleaseZone::height_over`]), the lowest just
/// touching the surface (so the slab does not drop on release), a small deterministic jitter
/// breaking the lattice's symmetry. A lattice site stands for an equal share of the shape's area
/// within the terrain's extent (none is released over NODATA holes), and a column's particles
/// share its volume (area share × h), so masses are `density · volume` (not a sphere's): the
/// released mass is ρ·V exactly, with V the slab's slope-normal thickness over the terrain's
/// true (inclined) area, and the radius is a resolution, independent of the depth.
pub fn release_particles(zone: &ReleaseZone, planes: &TerrainPlanes, max_radius: f32, limit: u64) -> Result<Vec<Particle>, ReleaseError> {
    release_particles_at(zone, Isometry2d::IDENTITY, planes, max_radius, limit)
}

/// As [`release_particles`], the outline placed by `place` (see [`zone_placement`]); the lattice
/// is laid on world axes either way.
pub fn release_particles_at(zone: &ReleaseZone, place: Isometry2d, planes: &TerrainPlanes, max_radius: f32, limit: u64) -> Result<Vec<Particle>, ReleaseError> {
    let r = zone.radius;
    if !(r.is_finite() && r > 0.0 && r <= max_radius) {
        return Err(ReleaseError::BadRadius(r, max_radius));
    }
    if !(zone.density.is_finite() && zone.density > 0.0) {
        return Err(ReleaseError::BadDensity(zone.density));
    }
    if !(zone.depth.is_finite() && zone.depth > 0.0) {
        return Err(ReleaseError::BadDepth(zone.depth));
    }
    // Only the part over the terrain can release, which also bounds the work for huge shapes.
    let (lo, hi) = zone.shape.bounds_placed(place);
    let (lo, hi) = (lo.max(planes.origin), hi.min(planes.origin + planes.size()));
    if !(lo.is_finite() && hi.is_finite()) {
        return Err(ReleaseError::Empty);
    }
    let identity = place == Isometry2d::IDENTITY;
    let inside = |p: Vec2| zone.shape.contains(if identity { p } else { place.inverse_transform_point(p) });
    let spacing = release_spacing(r);
    let cols = ((hi - lo) / spacing).floor();
    if !(cols.x >= 0.0 && cols.y >= 0.0) {
        return Err(ReleaseError::Empty);
    }
    let layers = |ny: f32| (zone.height_over(ny) / (2.0 * r)).round().max(1.0) as u64;
    // Lattice sites inside the shape and the terrain's extent; each stands for an equal share of
    // the area. Columns rise from the sites over terrain (not over NODATA holes, whose share of
    // the area is not released), with their ground height and plane normal.
    let sites = (0..=cols.y as u32)
        .flat_map(|iz| (0..=cols.x as u32).map(move |ix| lo + Vec2::new(ix as f32, iz as f32) * spacing))
        .filter(|&p| inside(p) && planes.in_extent(p.x, p.y));
    let columns = sites.clone().filter_map(|p| {
        let plane = planes.plane_at(p.x, p.y)?;
        Some((p, (plane.w - plane.x * p.x - plane.z * p.y) / plane.y, plane.y))
    });
    if (cols.x as u64 + 1) * (cols.y as u64 + 1) > limit {
        // Counted without keeping the columns, which may be far too many to hold.
        let count: u64 = columns.clone().map(|(_, _, ny)| layers(ny)).sum();
        if count > limit {
            return Err(ReleaseError::TooMany(count, limit));
        }
    }
    let columns: Vec<(Vec2, f32, f32)> = columns.collect();
    let count: u64 = columns.iter().map(|&(_, _, ny)| layers(ny)).sum();
    if count > limit {
        return Err(ReleaseError::TooMany(count, limit));
    }
    if columns.is_empty() {
        return Err(ReleaseError::Empty);
    }
    let (t_lo, t_hi) = (planes.origin, planes.origin + planes.size());
    let area = if identity { zone.shape.area_within(t_lo, t_hi) } else { zone.shape.area_placed(place, t_lo, t_hi) };
    let column_area = area as f64 / sites.count() as f64;
    let mut out = Vec::new();
    for (p, ground, ny) in columns {
        let n = layers(ny);
        let mass = (zone.density as f64 * column_area * zone.height_over(ny) as f64 / n as f64) as f32;
        for k in 0..n {
            let seed = (out.len() as u32).wrapping_mul(2654435761);
            let jitter = Vec2::new((seed & 0xff) as f32, ((seed >> 8) & 0xff) as f32) / 255.0 - 0.5;
            let xz = p + jitter * 0.02 * r;
            let y = ground + r * 1.001 / ny + k as f32 * spacing;
            out.push(Particle::new(Vec3::new(xz.x, y, xz.y), zone.velocity, r, mass));
        }
    }
    Ok(out)
}
