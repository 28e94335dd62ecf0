// Contact forces, gathered over the 27 cells around a particle: the paper's law (Eqs. 3–11) or the
// granular law (granular.md §1) with per-contact history. Each particle sums its own force and
// writes its own history, so no atomics are needed. Twin of `contact_force`, `granular_force` and
// `gather_force` in cpu.rs.

const CONTACT_PAPER: u32 = 0u;
const CONTACT_GRANULAR: u32 = 1u;
const CONTACT_SLOTS: u32 = 8u;

struct ContactSlot {
    // The partner's slot + 1 in the order the entry was written in; 0: empty.
    partner: u32,
    // The tangential displacement ξ (m); an array keeps the entry at 16 bytes.
    xi: array<f32, 3>,
}

@group(0) @binding(1) var<storage, read> sorted: array<Particle>;
// The sorted values: sorted_values[k] is the slot particle k had in the previous substep's order.
@group(0) @binding(13) var<storage, read> sorted_values: array<u32>;
// Contact history in the previous substep's order (read) and in this one's (written).
@group(0) @binding(14) var<storage, read> history_in: array<ContactSlot>;
@group(0) @binding(15) var<storage, read_write> history_out: array<ContactSlot>;

// Where a (centre pa, radius ra) touches b: (unit normal n from b to a, centre distance), or a
// negative distance when they do not touch (or coincide). Twin of `touching` in cpu.rs.
fn touching(pa: vec3<f32>, ra: f32, b: Particle) -> vec4<f32> {
    let d = pa - b.pos_radius.xyz;
    let dist2 = dot(d, d);
    let reach = ra + b.pos_radius.w;
    if !(dist2 < reach * reach && dist2 > 1e-12) {
        return vec4<f32>(-1.0);
    }
    let dist = sqrt(dist2);
    return vec4<f32>(d / dist, dist);
}

// Force on a from b (N): spring k·δ·n, damping μ·Δv, shear α·Δv_t, attraction −β·d.
fn contact_force(pa: vec3<f32>, va: vec3<f32>, ra: f32, b: Particle) -> vec3<f32> {
    let t = touching(pa, ra, b);
    if t.w < 0.0 {
        return vec3<f32>(0.0);
    }
    let n = t.xyz;
    let dist = t.w;
    let d = pa - b.pos_radius.xyz;
    let reach = ra + b.pos_radius.w;
    let dv = b.vel_inv_mass.xyz - va;
    let dv_t = dv - dot(dv, n) * n;
    return sim.spring * (reach - dist) * n + sim.damping * dv + sim.shear * dv_t - sim.attraction * d;
}

// Granular force on a from the particle b at sorted slot k (N): normal spring–dashpot clamped at
// zero, tangential spring on the contact's displacement ξ with a dashpot, capped at μ_p·F_n
// (sliding rescales ξ to the cap), cohesion −β·d. Records ξ in a's new history at slot j.
// `remembered` is a's history from the last substep, `kept` how many new entries are written.
fn granular_force(
    j: u32,
    pa: vec3<f32>,
    va: vec3<f32>,
    ra: f32,
    inv_ma: f32,
    b: Particle,
    k: u32,
    remembered: ptr<function, array<ContactSlot, CONTACT_SLOTS>>,
    kept: ptr<function, u32>,
) -> vec3<f32> {
    let t = touching(pa, ra, b);
    if t.w < 0.0 {
        return vec3<f32>(0.0);
    }
    let n = t.xyz;
    let dist = t.w;
    let d = pa - b.pos_radius.xyz;
    let reach = ra + b.pos_radius.w;
    let v = va - b.vel_inv_mass.xyz;
    let vn = dot(v, n);
    let vt = v - vn * n;
    let eta_n = 2.0 * sim.damping_ratio * sqrt(sim.spring / (inv_ma + b.vel_inv_mass.w));
    let f_n = max(sim.spring * (reach - dist) - eta_n * vn, 0.0);
    // The contact's displacement from the last substep, turned into the current tangent plane.
    let partner = sorted_values[k] + 1u;
    var xi = vec3<f32>(0.0);
    for (var e = 0u; e < CONTACT_SLOTS; e++) {
        if (*remembered)[e].partner == partner {
            xi = vec3<f32>((*remembered)[e].xi[0], (*remembered)[e].xi[1], (*remembered)[e].xi[2]);
            break;
        }
    }
    let len = length(xi);
    xi -= dot(xi, n) * n;
    let turned = length(xi);
    if turned > 0.0 {
        xi *= len / turned;
    }
    xi += vt * sim.dt;
    let k_t = sim.tangential_ratio * sim.spring;
    let eta_t = 0.5 * eta_n;
    var f_t = -k_t * xi - eta_t * vt;
    let cap = sim.particle_friction * f_n;
    let f_t_len = length(f_t);
    if f_t_len > cap {
        f_t *= cap / f_t_len;
        xi = -(f_t + eta_t * vt) / k_t;
    }
    if *kept < CONTACT_SLOTS {
        history_out[j * CONTACT_SLOTS + *kept] = ContactSlot(k + 1u, array<f32, 3>(xi.x, xi.y, xi.z));
        *kept += 1u;
    }
    return f_n * n + f_t - sim.attraction * d;
}

// Total contact force on the particle at sorted slot j, over the 27 cells around it (z, then y,
// then x; within a cell by sorted slot). With the granular law, also writes its new history
// (entries for up to CONTACT_SLOTS contacts, the rest cleared). The two laws have a loop each so
// that the paper's pays nothing for the granular one's state.
fn gather_force(j: u32, pa: vec3<f32>, va: vec3<f32>, ra: f32, inv_ma: f32) -> vec3<f32> {
    if sim.contact_model == CONTACT_GRANULAR {
        return gather_granular(j, pa, va, ra, inv_ma);
    }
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

fn gather_granular(j: u32, pa: vec3<f32>, va: vec3<f32>, ra: f32, inv_ma: f32) -> vec3<f32> {
    var remembered: array<ContactSlot, CONTACT_SLOTS>;
    let old = sorted_values[j] * CONTACT_SLOTS;
    for (var e = 0u; e < CONTACT_SLOTS; e++) {
        remembered[e] = history_in[old + e];
    }
    var kept = 0u;
    let home = cell_coord(pa);
    var force = vec3<f32>(0.0);
    for (var dz = -1; dz <= 1; dz++) {
        for (var dy = -1; dy <= 1; dy++) {
            for (var dx = -1; dx <= 1; dx++) {
                let range = cell_range(cell_id(home + vec3<i32>(dx, dy, dz)));
                for (var k = range.x; k < range.y; k++) {
                    force += granular_force(j, pa, va, ra, inv_ma, sorted[k], k, &remembered, &kept);
                }
            }
        }
    }
    for (var e = kept; e < CONTACT_SLOTS; e++) {
        history_out[j * CONTACT_SLOTS + e] = ContactSlot(0u, array<f32, 3>(0.0, 0.0, 0.0));
    }
    return force;
}
