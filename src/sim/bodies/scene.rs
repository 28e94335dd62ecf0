//! The bodies of one frame as both simulation paths read them: GPU mirrors, their collision planes
//! and the column broad phase.

use bevy::math::{UVec2, Vec2, Vec3, Vec4};

use super::layout::{CouplingUniform, GpuBody, SHAPE_NONE};

/// Most broad-phase columns per axis.
pub const MAX_BROAD_DIMS: u32 = 256;

/// Bodies, planes and broad phase of one frame. Index `i` of `bodies` is the body's slot, the
/// index of its impulse sum. Invariant: `broad` lists every non-empty slot in each column its
/// bounding sphere (grown by the largest particle radius) overlaps; the columns cover exactly the
/// union of those spheres' boxes, so a particle outside them has no candidates.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BodyScene {
    pub uniform: CouplingUniform,
    pub bodies: Vec<GpuBody>,
    /// Local half-spaces `(n̂, d)` of the convex bodies.
    pub planes: Vec<Vec4>,
    /// Column ranges, then body indices (see [`CouplingUniform`]).
    pub broad: Vec<u32>,
}

/// The (x, z) box a body can touch a particle in: its bounding sphere grown by `max_radius`.
fn reach(b: &GpuBody, max_radius: f32) -> Option<(Vec2, Vec2)> {
    let (c, r) = (Vec2::new(b.position.x, b.position.z), b.bound + max_radius);
    (b.shape != SHAPE_NONE && c.is_finite() && r.is_finite()).then_some((c - r, c + r))
}

impl BodyScene {
    /// Bins `bodies` into columns of about `cell` metres over the region they can reach (at most
    /// [`MAX_BROAD_DIMS`] per axis: the columns grow for a wider region).
    pub fn build(bodies: Vec<GpuBody>, planes: Vec<Vec4>, max_radius: f32, cell: f32, quantum: f32) -> Self {
        let (lo, hi) = bodies.iter().filter_map(|b| reach(b, max_radius)).fold((Vec2::INFINITY, Vec2::NEG_INFINITY), |(lo, hi), (a, b)| (lo.min(a), hi.max(b)));
        let (origin, cell, dims) = if lo.x <= hi.x {
            let extent = hi - lo;
            let cell = cell.max(extent.max_element() / MAX_BROAD_DIMS as f32).max(1e-3);
            (lo, cell, (extent / cell).ceil().as_uvec2().clamp(UVec2::ONE, UVec2::splat(MAX_BROAD_DIMS)))
        } else {
            (Vec2::ZERO, 1.0, UVec2::ZERO)
        };
        let columns = (dims.x * dims.y) as usize;
        let column = |p: Vec2| ((p - origin) / cell).floor().clamp(Vec2::ZERO, (dims.max(UVec2::ONE) - 1).as_vec2()).as_uvec2();
        let rects: Vec<(u32, UVec2, UVec2)> =
            bodies.iter().enumerate().filter_map(|(i, b)| reach(b, max_radius).map(|(a, b)| (i as u32, column(a), column(b)))).collect();
        let cells_of = |&(_, a, b): &(u32, UVec2, UVec2)| (a.y..=b.y).flat_map(move |z| (a.x..=b.x).map(move |x| (z * dims.x + x) as usize));
        // Counting sort: column sizes, their starts, then the indices in body order.
        let mut broad = vec![0u32; 2 * columns];
        for c in rects.iter().flat_map(cells_of) {
            broad[2 * c + 1] += 1;
        }
        let mut start = 2 * columns as u32;
        for c in 0..columns {
            broad[2 * c] = start;
            start += broad[2 * c + 1];
            broad[2 * c + 1] = 0;
        }
        broad.resize(start as usize, 0);
        for rect in &rects {
            for c in cells_of(rect) {
                let slot = broad[2 * c] + broad[2 * c + 1];
                broad[slot as usize] = rect.0;
                broad[2 * c + 1] += 1;
            }
        }
        let uniform = CouplingUniform {
            broad_origin: origin.to_array(),
            broad_cell: cell,
            num_bodies: bodies.len() as u32,
            broad_dims: dims.to_array(),
            impulse_quantum: quantum,
            _pad: 0,
        };
        Self { uniform, bodies, planes, broad }
    }

    pub fn is_empty(&self) -> bool {
        self.uniform.num_bodies == 0
    }

    /// The column under `p`, if `p` is over the columns.
    fn column(&self, p: Vec3) -> Option<usize> {
        let u = &self.uniform;
        let dims = UVec2::from_array(u.broad_dims);
        // Checked before flooring: for f ≥ 0 truncation is the floor, with no libm call.
        let f = (Vec2::new(p.x, p.z) - Vec2::from_array(u.broad_origin)) / u.broad_cell;
        (f.x >= 0.0 && f.y >= 0.0 && f.x < dims.x as f32 && f.y < dims.y as f32).then(|| (f.y as u32 * dims.x + f.x as u32) as usize)
    }

    /// Whether `p` is over the columns, where a particle reads its column's range (never without
    /// bodies, which have no columns).
    pub fn covers(&self, p: Vec3) -> bool {
        self.column(p).is_some()
    }

    /// Body indices of the column under `p`; none outside the columns (twin of `broad_range` in
    /// bodies.wgsl).
    pub fn candidates(&self, p: Vec3) -> &[u32] {
        // Without bodies there are no columns: not even the division that would find none.
        if self.is_empty() {
            return &[];
        }
        let Some(c) = self.column(p) else { return &[] };
        let start = self.broad[2 * c] as usize;
        &self.broad[start..start + self.broad[2 * c + 1] as usize]
    }
}
