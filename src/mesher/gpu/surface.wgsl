// Shared by the mesher's kernels: its uniform, the layout of the small `state` buffer, the
// case table, and index helpers. Twins: `MesherUniform` in field.rs, `STATE_*` in gpu/mod.rs.

struct MesherUniform {
    fixed_origin: vec3<f32>,
    voxel_size: f32,
    dims: vec3<u32>,
    follow: u32,
    iso: f32,
    mass_scale: f32,
    radius_ref: f32,
    max_triangles: u32,
}

@group(0) @binding(1) var<uniform> mesher: MesherUniform;

// state[] (word offsets `STATE_*`, shared constants): generate's dispatch args (0..3), the draw
// args (4..8), triangles before clamping (8), active voxels (9), window origin as f32 bits
// (12..15), bounds as ordered u32s (16..22). The per-brick passes' dispatch args and the listed
// bricks' count are a buffer of their own (`brick_args`), which they read as an indirect buffer
// and as storage at once (wgpu forbids that of a buffer one of them writes).
// Case table: offsets[0..257] then triangle edge indices (see tables.rs).
const CASE_EDGES: u32 = 257u;

fn sample_dims() -> vec3<u32> {
    return mesher.dims + vec3<u32>(1u);
}

fn voxel_coord(v: u32) -> vec3<u32> {
    return vec3<u32>(v % mesher.dims.x, v / mesher.dims.x % mesher.dims.y, v / (mesher.dims.x * mesher.dims.y));
}

fn sample_index(s: vec3<u32>) -> u32 {
    let d = sample_dims();
    return s.x + s.y * d.x + s.z * d.x * d.y;
}

// Bricks of MESHER_BRICK³ samples over the sample grid (twin of `MesherUniform::brick_dims`).
fn brick_dims() -> vec3<u32> {
    return (sample_dims() + vec3<u32>(MESHER_BRICK - 1u)) / MESHER_BRICK;
}

fn num_bricks() -> u32 {
    let b = brick_dims();
    return b.x * b.y * b.z;
}

// The index of the brick at brick coordinates b.
fn brick_id(b: vec3<u32>) -> u32 {
    let d = brick_dims();
    return b.x + b.y * d.x + b.z * d.x * d.y;
}

// Samples (and voxels) of one brick, and each thread's share of them in a per-brick pass.
const BRICK_SAMPLES: u32 = MESHER_BRICK * MESHER_BRICK * MESHER_BRICK;
const BRICK_SHARE: u32 = BRICK_SAMPLES / WORKGROUP_SIZE;

// Brick coordinates of brick b.
fn brick_coord(b: u32) -> vec3<u32> {
    let d = brick_dims();
    return vec3<u32>(b % d.x, b / d.x % d.y, b / (d.x * d.y));
}

// The j-th sample of a brick from its lowest corner, x fastest.
fn brick_offset(j: u32) -> vec3<u32> {
    return vec3<u32>(j % MESHER_BRICK, j / MESHER_BRICK % MESHER_BRICK, j / (MESHER_BRICK * MESHER_BRICK));
}

fn voxel_id(base: vec3<u32>) -> u32 {
    return base.x + base.y * mesher.dims.x + base.z * mesher.dims.x * mesher.dims.y;
}

// The samples within `h` (m) of a point `c` voxels from the window's origin: a box a thousandth
// of a voxel wider against rounding, clipped to the window (empty when it misses it).
struct SupportBox {
    lo: vec3<u32>,
    hi: vec3<u32>,
    empty: bool,
}

fn support_box(c: vec3<f32>, h: f32) -> SupportBox {
    let reach = h / mesher.voxel_size + 1e-3;
    let lo = max(ceil(c - reach), vec3<f32>(0.0));
    let hi = min(floor(c + reach), vec3<f32>(sample_dims() - vec3<u32>(1u)));
    return SupportBox(vec3<u32>(lo), vec3<u32>(max(hi, vec3<f32>(0.0))), any(lo > hi));
}

// A particle's term of the field (Eq. 16, field.rs) at distance g (m) from it, support h (m).
fn field_term(g: f32, inv_mass: f32, h: f32) -> f32 {
    let q = g / h;
    let w = (1.0 - q * q) * (1.0 - q * q);
    return mesher.mass_scale / inv_mass * mesher.radius_ref / max(g, 0.1 * mesher.radius_ref) * w;
}

// The term in whole counts (FIELD_COUNTS a unit), rounded (twin of `field_counts` in field.rs).
fn field_counts(term: f32) -> u32 {
    return u32(term * FIELD_COUNTS + 0.5);
}

// Indirect dispatch arguments for `groups` workgroups, folded past 65 535 per axis (twin of
// `dispatch_dims` in compute/mod.rs).
fn dispatch_args(groups: u32) -> vec3<u32> {
    let x = min(groups, 65535u);
    return vec3<u32>(x, select(1u, (groups + x - 1u) / x, x > 0u), 1u);
}

fn corner_offset(c: u32) -> vec3<u32> {
    return vec3<u32>(c & 1u, (c >> 1u) & 1u, (c >> 2u) & 1u);
}
