// Contact forces (Eqs. 3–11), gathered over the 27 cells around a particle. Each particle sums
// its own force, so no atomics are needed. Twin of `contact_force` / `gather_force` in cpu.rs.

@group(0) @binding(1) var<storage, read> sorted: array<Particle>;

// Force on a from b (N): spring k·δ·n, damping μ·Δv, shear α·Δv_t, attraction −β·d.
fn contact_force(pa: vec3<f32>, va: vec3<f32>, ra: f32, b: Particle) -> vec3<f32> {
    let d = pa - b.pos_radius.xyz;
    let dist2 = dot(d, d);
    let reach = ra + b.pos_radius.w;
    if !(dist2 < reach * reach && dist2 > 1e-12) {
        return vec3<f32>(0.0);
    }
    let dist = sqrt(dist2);
    let n = d / dist;
    let dv = b.vel_inv_mass.xyz - va;
    let dv_t = dv - dot(dv, n) * n;
    return sim.spring * (reach - dist) * n + sim.damping * dv + sim.shear * dv_t - sim.attraction * d;
}

fn gather_force(pa: vec3<f32>, va: vec3<f32>, ra: f32) -> vec3<f32> {
    let home = cell_coord(pa);
    var force = vec3<f32>(0.0);
    for (var dz = -1; dz <= 1; dz++) {
        for (var dy = -1; dy <= 1; dy++) {
            for (var dx = -1; dx <= 1; dx++) {
                let range = cell_range(cell_id(home + vec3<i32>(dx, dy, dz)));
                for (var k = range.x; k < range.y; k++) {
                    // The particle itself is among the candidates and adds exactly zero.
                    force += contact_force(pa, va, ra, sorted[k]);
                }
            }
        }
    }
    return force;
}
