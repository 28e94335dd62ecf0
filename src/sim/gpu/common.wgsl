// Layouts shared by the simulation kernels; twins of `sim/layout.rs` (checked by a test).
// `Particle` comes from particle.wgsl, a part of every module that reads particles.

struct SimUniform {
    spring: f32,
    damping: f32,
    shear: f32,
    attraction: f32,
    gravity: vec3<f32>,
    dt: f32,
    grid_dims: vec3<u32>,
    num_cells: u32,
    terrain_origin: vec2<f32>,
    terrain_cell: f32,
    cell_size: f32,
    terrain_dims: vec2<u32>,
    friction_law: u32,
    num_particles: u32,
    restitution: f32,
    friction: f32,
    coulomb_mu: f32,
    voellmy_xi: f32,
    terrain_attraction: f32,
    attraction_range: f32,
    contact_model: u32,
    damping_ratio: f32,
    particle_friction: f32,
    tangential_ratio: f32,
    flow_density: f32,
    rolling_friction: f32,
    bake_speed: f32,
    bake_time: f32,
    deposit_laid: u32,
    resistance_laid: u32,
    earth_pressure: f32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

struct ContactSlot {
    // The partner's slot + 1 in the order the entry was written in; 0: empty.
    partner: u32,
    // The tangential displacement ξ (m); an array keeps the entry at 16 bytes.
    xi: array<f32, 3>,
}

// What the granular law carries over for one particle slot (128 bytes).
struct ParticleHistory {
    // Angular velocity ω (rad/s).
    spin: vec3<f32>,
    // Time (s) slower than sim.bake_speed without a break.
    rest: f32,
    contacts: array<ContactSlot, CONTACT_SLOTS>,
}

@group(0) @binding(0) var<uniform> sim: SimUniform;

// The terrain friction laws (`SimUniform::friction_law`) are the shared constants `FRICTION_*`.
// Whether the friction law is depth-averaged, so the step reads the flow depth field and the
// hash and cells passes build it. Twin of `depth_averaged` in cpu.rs.
fn depth_averaged() -> bool {
    return sim.friction_law == FRICTION_VOELLMY || sim.friction_law == FRICTION_SAMOSAT;
}

// The terrain cell (x, z) under horizontal position xz, or (-1, -1) off the terrain's extent.
fn depth_cell(xz: vec2<f32>) -> vec2<i32> {
    let f = floor((xz - sim.terrain_origin) / sim.terrain_cell);
    if f.x >= 0.0 && f.y >= 0.0 && f.x < f32(sim.terrain_dims.x) && f.y < f32(sim.terrain_dims.y) {
        return vec2<i32>(f);
    }
    return vec2<i32>(-1);
}

// Index of terrain cell c, or -1 when c is off the terrain.
fn depth_index(c: vec2<i32>) -> i32 {
    if c.x < 0 || c.y < 0 || c.x >= i32(sim.terrain_dims.x) || c.y >= i32(sim.terrain_dims.y) {
        return -1;
    }
    return c.y * i32(sim.terrain_dims.x) + c.x;
}

// A particle's volume in the flow depth field, in counts of DEPTH_QUANTUM.
fn depth_counts(p: Particle) -> u32 {
    return u32(round(1.0 / (p.vel_inv_mass.w * sim.flow_density * DEPTH_QUANTUM)));
}

fn is_alive(p: Particle) -> bool {
    return p.pos_radius.w > 0.0;
}

// No NaN or infinity in any component (exponent bits not all set).
fn finite3(v: vec3<f32>) -> bool {
    let e = bitcast<vec3<u32>>(v) & vec3<u32>(0x7f800000u);
    return all(e != vec3<u32>(0x7f800000u));
}

// Whether a particle takes part in contacts: alive with a finite state. A non-finite particle
// is kept out of every cell (so it cannot poison its neighbours) and removed by the step.
fn in_grid(p: Particle) -> bool {
    return is_alive(p) && finite3(p.pos_radius.xyz) && finite3(p.vel_inv_mass.xyz);
}

// Eq. 1 before the modulo.
fn cell_coord(p: vec3<f32>) -> vec3<i32> {
    return vec3<i32>(floor(p / sim.cell_size));
}

// Eq. 1's wrap (power-of-two dims), each fold of x and z shifted in y by its skew (twin of
// `SimGrid::wrapped`; i32 arithmetic wraps, and >> on i32 is the floor division by the dims).
fn wrapped_cell(c: vec3<i32>) -> vec3<u32> {
    let fold = vec2<i32>(c.x >> countTrailingZeros(sim.grid_dims.x), c.z >> countTrailingZeros(sim.grid_dims.z));
    let y = c.y + fold.x * FOLD_SKEW_X + fold.y * FOLD_SKEW_Z;
    return vec3<u32>(vec3<i32>(c.x, y, c.z) & (vec3<i32>(sim.grid_dims) - vec3<i32>(1)));
}

// Eq. 2's linear id of the wrapped cell.
fn cell_id(c: vec3<i32>) -> u32 {
    let g = wrapped_cell(c);
    return g.x + g.y * sim.grid_dims.x + g.z * sim.grid_dims.x * sim.grid_dims.y;
}

// A particle's sort key: its cell, or num_cells (after every cell) where it is not in the grid.
fn sort_key(p: Particle) -> u32 {
    if !in_grid(p) {
        return sim.num_cells;
    }
    return cell_id(cell_coord(p.pos_radius.xyz));
}
