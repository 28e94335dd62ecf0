//! Pre-fracturing a slab into Voronoi slates: convex cells of jittered seeds, and which cells share
//! an edge (where the breakable joints go).

use bevy::math::{Rect, Vec2};

/// A convex polygon (counter-clockwise seen from +y, in x–z) with, per edge `i` (corner `i` to
/// `i + 1`), the neighbouring cell across it (`None`: the slab's boundary).
#[derive(Clone, Debug, PartialEq)]
pub struct Cell {
    /// The Voronoi seed of the cell.
    pub seed: Vec2,
    /// Corners, counter-clockwise seen from +y.
    pub corners: Vec<Vec2>,
    /// Per edge, the cell across it.
    pub neighbours: Vec<Option<usize>>,
}

impl Cell {
    /// Area (m²) and centroid of the polygon.
    pub fn area_centroid(&self) -> (f32, Vec2) {
        let n = self.corners.len();
        let (mut area, mut c) = (0.0, Vec2::ZERO);
        for i in 0..n {
            let (a, b) = (self.corners[i], self.corners[(i + 1) % n]);
            let cross = a.x * b.y - b.x * a.y;
            area += cross;
            c += (a + b) * cross;
        }
        area *= 0.5;
        if area.abs() < 1e-12 {
            return (0.0, self.seed);
        }
        (area.abs(), c / (6.0 * area))
    }
}

/// A shared edge between cells `a < b`: its end points.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SharedEdge {
    /// The lower-numbered cell.
    pub a: usize,
    /// The higher-numbered cell.
    pub b: usize,
    /// One end of the edge (x, z).
    pub from: Vec2,
    /// The other end.
    pub to: Vec2,
}

/// Seeds on a jittered grid of about `count` cells over `bounds` (exactly `count`, seeded by `seed`).
pub fn jittered_seeds(bounds: Rect, count: usize, seed: u64) -> Vec<Vec2> {
    let size = bounds.size();
    let cols = ((count as f32 * size.x / size.y).sqrt().round() as usize).max(1);
    let rows = count.div_ceil(cols).max(1);
    let cell = size / Vec2::new(cols as f32, rows as f32);
    let mut state = seed ^ 0x9e37_79b9_7f4a_7c15;
    let mut next = move || {
        // splitmix64
        state = state.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = state;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        ((z ^ (z >> 31)) >> 40) as f32 / (1u64 << 24) as f32
    };
    (0..count)
        .map(|k| {
            let (i, j) = (k % cols, k / cols);
            // The last row may be short: spread its seeds over the full width.
            let in_row = if j + 1 == rows { count - j * cols } else { cols };
            let w = size.x / in_row as f32;
            let jitter = Vec2::new(next(), next()) * 0.7 + 0.15;
            bounds.min + Vec2::new((i as f32 + jitter.x) * w, (j as f32 + jitter.y) * cell.y)
        })
        .collect()
}

/// Keeps the part of `poly` with `n·p ≤ d`; the new edge is labelled `label`.
fn clip(poly: &[(Vec2, Option<usize>)], n: Vec2, d: f32, label: usize) -> Vec<(Vec2, Option<usize>)> {
    let mut out = Vec::with_capacity(poly.len() + 1);
    for i in 0..poly.len() {
        let (a, edge) = poly[i];
        let b = poly[(i + 1) % poly.len()].0;
        let (da, db) = (n.dot(a) - d, n.dot(b) - d);
        if da <= 0.0 {
            out.push((a, edge));
        }
        if (da <= 0.0) != (db <= 0.0) {
            let t = da / (da - db);
            let p = a + (b - a) * t;
            // Entering the kept side, the crossing starts the rest of edge `a→b`; leaving it,
            // the crossing starts the new edge along the bisector.
            out.push((p, if da <= 0.0 { Some(label) } else { edge }));
        }
    }
    out
}

/// The Voronoi cells of `seeds` inside `bounds`, and the edges neighbouring cells share.
pub fn voronoi(bounds: Rect, seeds: &[Vec2]) -> (Vec<Cell>, Vec<SharedEdge>) {
    // Counter-clockwise seen from +y: clockwise with x drawn right and z up.
    let rect: Vec<(Vec2, Option<usize>)> =
        [bounds.min, Vec2::new(bounds.min.x, bounds.max.y), bounds.max, Vec2::new(bounds.max.x, bounds.min.y)].map(|p| (p, None)).to_vec();
    let cells: Vec<Cell> = seeds
        .iter()
        .enumerate()
        .map(|(i, &s)| {
            let mut poly = rect.clone();
            for (j, &t) in seeds.iter().enumerate() {
                if i == j || poly.is_empty() {
                    continue;
                }
                let n = t - s;
                poly = clip(&poly, n, n.dot((s + t) * 0.5), j);
            }
            poly.dedup_by(|a, b| a.0.distance(b.0) < 1e-5);
            Cell { seed: s, corners: poly.iter().map(|p| p.0).collect(), neighbours: poly.iter().map(|p| p.1).collect() }
        })
        .collect();
    let mut edges = Vec::new();
    for (a, cell) in cells.iter().enumerate() {
        let n = cell.corners.len();
        for k in 0..n {
            if let Some(b) = cell.neighbours[k]
                && b > a
            {
                let (from, to) = (cell.corners[k], cell.corners[(k + 1) % n]);
                if from.distance(to) > 1e-3 {
                    edges.push(SharedEdge { a, b, from, to });
                }
            }
        }
    }
    (cells, edges)
}
