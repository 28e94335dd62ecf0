// Terrain collision (Eqs. 13–15) against the plane of the triangle under the particle.
// Twins of `terrain_velocity` and `terrain_project` in cpu.rs.

// Basal deceleration (m/s²) of the depth-averaged laws at speed u, flow depth h and g·cos θ = g_n.
// Twin of `basal_deceleration` in cpu.rs.
fn basal_deceleration(u: f32, h: f32, g_n: f32) -> f32 {
    if sim.friction_law == FRICTION_VOELLMY {
        return sim.coulomb_mu * g_n + length(sim.gravity) * u * u / (sim.voellmy_xi * max(h, 1e-3));
    }
    let hr = max(h, SAMOSAT_R);
    let rs = u * u / max(g_n * hr, 1e-6);
    let log_law = log(hr / SAMOSAT_R) / SAMOSAT_KAPPA + SAMOSAT_B;
    return sim.coulomb_mu * (1.0 + SAMOSAT_RS0 / (SAMOSAT_RS0 + rs)) * g_n + u * u / (hr * log_law * log_law);
}

// The heightmap's samples as f32 bits, (terrain_dims + 1) per row; NaN: no data.
@group(0) @binding(4) var<storage, read> heights: array<u32>;
// The flow depth field of this substep (see hash.wgsl and cells.wgsl).
@group(0) @binding(16) var<storage, read> depth_field: array<u32>;
// The deposit of baked snow on the height samples, in counts of DEPTH_QUANTUM m³ (bake.wgsl).
@group(0) @binding(17) var<storage, read> deposit: array<u32>;
// Resistance areas (forest): a drag coefficient c_res per terrain cell (read while
// sim.resistance_laid), adding c_res·u²/h to the depth-averaged laws' deceleration.
@group(0) @binding(18) var<storage, read> resistance: array<f32>;

// The resistance coefficient of the terrain cell under p (0 outside the areas). Twin of
// `resistance_at` in cpu.rs.
fn resistance_at(p: vec3<f32>) -> f32 {
    let k = depth_index(depth_cell(p.xz));
    if sim.resistance_laid == 0u || k < 0 {
        return 0.0;
    }
    return resistance[k];
}

// Height (m) one count of the deposit adds at a sample. Twin of `deposit_height` in cpu.rs.
fn deposit_height(counts: u32) -> f32 {
    return f32(counts) * (DEPTH_QUANTUM / (sim.terrain_cell * sim.terrain_cell));
}

// The flow depth field around p, cos θ = n_y of the plane under p: x the mean slope-normal
// thickness (m) over the 3 × 3 terrain cells around p, y the thickest of them (the column's
// reach, which the mean understates at the flow's edges and beside walls), zw the thickness's
// horizontal gradient (central differences averaged over the three rows). Twin of
// `flow_column` in cpu.rs.
fn flow_column(p: vec3<f32>, n_y: f32) -> vec4<f32> {
    let c = depth_cell(p.xz);
    if c.x < 0 {
        return vec4<f32>(0.0);
    }
    var volume = 0.0;
    var deepest = 0.0;
    var slope = vec2<f32>(0.0);
    for (var dz = -1; dz <= 1; dz++) {
        for (var dx = -1; dx <= 1; dx++) {
            let k = depth_index(c + vec2<i32>(dx, dz));
            if k >= 0 {
                let count = f32(depth_field[k]);
                volume += count;
                deepest = max(deepest, count);
                slope += vec2<f32>(f32(dx), f32(dz)) * count;
            }
        }
    }
    let thickness = DEPTH_QUANTUM / (sim.terrain_cell * sim.terrain_cell) * n_y;
    return vec4<f32>(volume / 9.0 * thickness, deepest * thickness, slope * (thickness / (6.0 * sim.terrain_cell)));
}

// The triangle under p as (cell x, cell z, triangle), or all ones off the terrain's extent: two
// positions over one triangle have one plane. Twin of `TerrainPlanes::triangle_at`.
fn triangle_under(p: vec3<f32>) -> vec3<u32> {
    let f = (p.xz - sim.terrain_origin) / sim.terrain_cell;
    if f.x >= 0.0 && f.y >= 0.0 && f.x < f32(sim.terrain_dims.x) && f.y < f32(sim.terrain_dims.y) {
        let cell = min(vec2<u32>(floor(f)), sim.terrain_dims - vec2<u32>(1u));
        let t = f - floor(f);
        return vec3<u32>(cell, select(1u, 0u, t.x >= t.y));
    }
    return vec3<u32>(0xffffffffu);
}

// The plane (n̂, d) of a triangle from `triangle_under`: all zeros off the terrain, outside its
// extent or over a hole (a triangle with a NODATA corner). Twin of
// `TerrainPlanes::triangle_plane`; each position's plane is found once and handed to the
// responses below.
fn triangle_plane(t: vec3<u32>) -> vec4<f32> {
    if t.x == 0xffffffffu {
        return vec4<f32>(0.0);
    }
    return cell_plane(t.xy, t.z);
}

// Whether a plane from `triangle_plane` is terrain.
fn is_terrain(plane: vec4<f32>) -> bool {
    return plane.y > 0.0;
}

// The plane of triangle `tri` of cell c from its corner heights, all zeros over a hole (a corner
// without data). Twin of `TerrainPlanes::plane`; the NaN test is on the bits, since shaders may
// assume floats are never NaN.
fn cell_plane(c: vec2<u32>, tri: u32) -> vec4<f32> {
    let w = sim.terrain_dims.x + 1u;
    let i = c.y * w + c.x;
    let bits = vec4<u32>(heights[i], heights[i + 1u], heights[i + w], heights[i + w + 1u]);
    if any((bits & vec4<u32>(0x7f800000u)) == vec4<u32>(0x7f800000u)) {
        return vec4<f32>(0.0);
    }
    // (h00, h10, h01, h11): the corners (0, 0), (1, 0), (0, 1), (1, 1) of the cell.
    var h = bitcast<vec4<f32>>(bits);
    if sim.deposit_laid != 0u {
        let snow = vec4<u32>(deposit[i], deposit[i + 1u], deposit[i + w], deposit[i + w + 1u]);
        h += vec4<f32>(deposit_height(snow.x), deposit_height(snow.y), deposit_height(snow.z), deposit_height(snow.w));
    }
    let s = sim.terrain_cell;
    var normal = vec3<f32>(-(h.y - h.x) / s, 1.0, -(h.w - h.y) / s);
    if tri == 1u {
        normal = vec3<f32>(-(h.w - h.z) / s, 1.0, -(h.z - h.x) / s);
    }
    let corner = vec3<f32>(sim.terrain_origin.x + f32(c.x) * s, h.x, sim.terrain_origin.y + f32(c.y) * s);
    let n = normalize(normal);
    return vec4<f32>(n, dot(n, corner));
}

// A particle is in contact when its centre is within r·CONTACT_SKIN (a shared constant) of its
// plane, so one resting exactly at distance r (as the projection leaves it) still counts.
// Normal part of a contact response (Eq. 14): the inward speed allowed this substep is just enough
// to close a remaining gap, or, touching, the restitution bounce of the `approach` speed (the
// normal speed before this substep's accelerations: a resting particle does not bounce, so it
// cannot chatter down a slope). Returns (outgoing normal speed, normal speed change); twin of
// `normal_response` in response.rs.
fn normal_response(vn: f32, approach: f32, gap: f32, restitution: f32) -> vec2<f32> {
    let close = max(gap, 0.0) / sim.dt;
    if vn < -close {
        var out = restitution * max(-approach, 0.0);
        if gap > 0.0 {
            out = -close;
        }
        return vec2<f32>(out, out - vn);
    }
    return vec2<f32>(vn, 0.0);
}

// Velocity response (Eqs. 14–15) against the plane under the particle's current position:
// attraction towards the surface, removal of the inward normal velocity plus restitution, and
// tangential friction by the chosen law: at the contact (viscous, Coulomb), or, for Voellmy and
// samosAT, as depth-averaged models apply it: the basal shear (for Voellmy τ_b = μ·ρgh·cos θ +
// ρg·u²/ξ) spread over the whole column, a deceleration τ_b/(ρh) of every particle within the
// column's reach of the surface, against the column's velocity: the mean velocity `flow` of the
// particle's neighbourhood (NEIGHBOUR_REACH), moved on by the particle's own change this substep
// (so a column that friction holds stays exactly at rest). Against each particle's own velocity,
// velocity fluctuations would point the friction every way. Where sim.earth_pressure > 0 the
// depth-averaged laws also push every particle of the column down the flow depth's gradient,
// −k·g·cos θ·∇h. `before` is the particle's velocity at the start of the substep.
fn terrain_velocity(plane: vec4<f32>, pos: vec3<f32>, vel: vec3<f32>, before: vec3<f32>, flow: vec3<f32>, r: f32) -> vec3<f32> {
    let n = plane.xyz;
    let dist = dot(n, pos) - plane.w;
    var v = vel;
    if dist < r + sim.attraction_range {
        v -= sim.terrain_attraction * sim.dt * n;
    }
    if dist < r * CONTACT_SKIN {
        let vn = dot(v, n);
        var vt = v - vn * n;
        let normal = normal_response(vn, dot(before, n), dist - r, sim.restitution);
        let vn_out = normal.x;
        let impulse = normal.y;
        let speed = length(vt);
        var loss = 0.0;
        if sim.friction_law == FRICTION_VISCOUS {
            loss = speed * (1.0 - 1.0 / (1.0 + sim.friction * sim.dt));
        } else if sim.friction_law == FRICTION_COULOMB {
            loss = sim.coulomb_mu * impulse;
        }
        if speed > 0.0 {
            vt *= max(speed - loss, 0.0) / speed;
        }
        v = vt + vn_out * n;
    }
    if depth_averaged() {
        let column = flow_column(pos, n.y);
        let h = column.x;
        if dist < column.y + r {
            let mean = flow + (v - before);
            let mean_t = mean - dot(mean, n) * n;
            let speed = length(mean_t);
            let g_n = max(-dot(sim.gravity, n), 0.0);
            let drag = resistance_at(pos) * speed * speed / max(h, 1e-3);
            let loss = min((basal_deceleration(speed, h, g_n) + drag) * sim.dt, speed);
            if speed > 0.0 {
                v -= mean_t * (loss / speed);
            }
            if sim.earth_pressure > 0.0 {
                // The shallow flow's pressure gradient, −k·g·cos θ·∇h along the slope.
                let grad = vec3<f32>(column.z, 0.0, column.w);
                v -= (grad - dot(grad, n) * n) * (sim.earth_pressure * g_n * sim.dt);
            }
        }
    }
    return v;
}

// The weight (N) a particle rests on `plane` with when it touches it, else 0; twin of
// `ground_support` in cpu.rs.
fn ground_support(plane: vec4<f32>, pos: vec3<f32>, r: f32, inv_mass: f32) -> f32 {
    let dist = dot(plane.xyz, pos) - plane.w;
    if dist < r * CONTACT_SKIN {
        return max(-dot(sim.gravity, plane.xyz), 0.0) / inv_mass;
    }
    return 0.0;
}

// Penetration resolution (Eq. 13): move the particle out along n̂ by r − Δc.
fn terrain_project(plane: vec4<f32>, pos: vec3<f32>, r: f32) -> vec3<f32> {
    let dist = dot(plane.xyz, pos) - plane.w;
    if dist < r {
        return pos + (r - dist) * plane.xyz;
    }
    return pos;
}
