//! Marching-cubes case tables, generated from the cube's topology instead of typed in.
//!
//! Corner `c` sits at `(c & 1, (c >> 1) & 1, (c >> 2) & 1)`; a case's bit `c` is set when corner
//! `c` is inside (field above the iso level). On each face the crossing edges are joined into
//! segments; a face with four crossings (two diagonal inside corners) cuts each inside corner off
//! on its own. Neighbouring cubes see the same face corners and so make the same choice, which
//! keeps the surface watertight. The segments close into loops, each oriented so its normal
//! points from inside to outside and fanned into triangles (counter-clockwise seen from outside).
//!
//! Internal, hidden from the documentation: the building blocks this crate's tests, benchmark and
//! scenario runner drive directly; not a stable API.

use std::sync::OnceLock;

/// The twelve cube edges as (lower corner, upper corner), grouped by axis x, y, z.
pub const EDGES: [(u8, u8); 12] = [(0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (0, 4), (1, 5), (2, 6), (3, 7)];

/// The six faces, corners in cyclic order.
const FACES: [[u8; 4]; 6] = [[0, 2, 6, 4], [1, 3, 7, 5], [0, 1, 5, 4], [2, 3, 7, 6], [0, 1, 3, 2], [4, 5, 7, 6]];

/// Position of a corner in the unit cube.
pub fn corner(c: u8) -> [f32; 3] {
    [(c & 1) as f32, ((c >> 1) & 1) as f32, ((c >> 2) & 1) as f32]
}

#[allow(clippy::expect_used, reason = "the marching-cubes tables are built from constants, not input")]
fn edge_between(a: u8, b: u8) -> u8 {
    let key = (a.min(b), a.max(b));
    EDGES.iter().position(|&e| e == key).expect("adjacent corners") as u8
}

/// The triangles of every case, flattened: case `c` owns
/// `edges[offsets[c] as usize..offsets[c + 1] as usize]`, three edge indices per triangle.
#[derive(Debug, Clone, PartialEq)]
pub struct CaseTables {
    pub offsets: Vec<u32>,
    pub edges: Vec<u32>,
}

impl CaseTables {
    pub fn triangles(&self, case: u8) -> &[u32] {
        &self.edges[self.offsets[case as usize] as usize..self.offsets[case as usize + 1] as usize]
    }
    /// The most triangles any case makes.
    pub fn max_triangles(&self) -> u32 {
        self.offsets.windows(2).map(|w| (w[1] - w[0]) / 3).max().unwrap_or(0)
    }
}

/// The tables, generated once.
pub fn case_tables() -> &'static CaseTables {
    static TABLES: OnceLock<CaseTables> = OnceLock::new();
    TABLES.get_or_init(|| {
        let mut offsets = vec![0];
        let mut edges = Vec::new();
        for case in 0..=255u8 {
            for tri in case_triangles(case) {
                edges.extend(tri.iter().map(|&e| e as u32));
            }
            offsets.push(edges.len() as u32);
        }
        CaseTables { offsets, edges }
    })
}

#[allow(clippy::expect_used, reason = "the marching-cubes tables are built from constants, not input")]
fn case_triangles(case: u8) -> Vec<[u8; 3]> {
    let inside = |c: u8| case >> c & 1 == 1;
    // Segments between crossing edges, face by face.
    let mut links: Vec<Vec<u8>> = vec![Vec::new(); 12];
    let mut link = |a: u8, b: u8| {
        links[a as usize].push(b);
        links[b as usize].push(a);
    };
    for face in FACES {
        let crossing: Vec<u8> = (0..4).filter(|&i| inside(face[i]) != inside(face[(i + 1) % 4])).map(|i| edge_between(face[i], face[(i + 1) % 4])).collect();
        match crossing.len() {
            2 => link(crossing[0], crossing[1]),
            4 => {
                for i in 0..4 {
                    if inside(face[i]) {
                        let prev = face[(i + 3) % 4];
                        let next = face[(i + 1) % 4];
                        link(edge_between(prev, face[i]), edge_between(face[i], next));
                    }
                }
            }
            _ => {}
        }
    }
    // Walk the loops.
    let mut used = [false; 12];
    let mut triangles = Vec::new();
    for start in 0..12u8 {
        if used[start as usize] || links[start as usize].is_empty() {
            continue;
        }
        let mut lp = vec![start];
        used[start as usize] = true;
        let mut prev = start;
        let mut cur = links[start as usize][0];
        while cur != start {
            used[cur as usize] = true;
            lp.push(cur);
            let next = links[cur as usize].iter().copied().find(|&n| n != prev).expect("closed loop");
            prev = cur;
            cur = next;
        }
        orient_outward(&mut lp, &inside);
        for i in 1..lp.len() - 1 {
            triangles.push([lp[0], lp[i], lp[i + 1]]);
        }
    }
    triangles
}

fn midpoint(e: u8) -> [f32; 3] {
    let (a, b) = EDGES[e as usize];
    let (pa, pb) = (corner(a), corner(b));
    [0.5 * (pa[0] + pb[0]), 0.5 * (pa[1] + pb[1]), 0.5 * (pa[2] + pb[2])]
}

/// Reverses `lp` unless its Newell normal points from the inside corners to the outside ones.
fn orient_outward(lp: &mut [u8], inside: &impl Fn(u8) -> bool) {
    let mut normal = [0.0f32; 3];
    let mut outward = [0.0f32; 3];
    for (i, &e) in lp.iter().enumerate() {
        let (p, q) = (midpoint(e), midpoint(lp[(i + 1) % lp.len()]));
        normal[0] += (p[1] - q[1]) * (p[2] + q[2]);
        normal[1] += (p[2] - q[2]) * (p[0] + q[0]);
        normal[2] += (p[0] - q[0]) * (p[1] + q[1]);
        let (a, b) = EDGES[e as usize];
        let (inner, outer) = if inside(a) { (a, b) } else { (b, a) };
        for (k, o) in outward.iter_mut().enumerate() {
            *o += corner(outer)[k] - corner(inner)[k];
        }
    }
    if normal[0] * outward[0] + normal[1] * outward[1] + normal[2] * outward[2] < 0.0 {
        lp.reverse();
    }
}
