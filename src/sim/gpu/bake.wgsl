// Baking, after a frame's substeps: every live particle at rest for sim.bake_time (its history's
// `rest`) is folded into the deposit and removed. Its volume (mass over the flow density, in
// counts of DEPTH_QUANTUM) is spread over the height samples within the footprint radius R of
// its centre by a cone's weight (1 − d/R), so the deposit's surface is smooth at the particle's
// scale (a narrower splat leaves spikes that pump energy into the snow landing on them); the
// counts add up exactly. Twin of `CpuSim::bake`, `footprint` and `bake_splat` in bake.rs.

@group(0) @binding(1) var<storage, read_write> particles: array<Particle>;
// The latest history, in the particles' order.
@group(0) @binding(2) var<storage, read> history: array<ParticleHistory>;
// The slots past the first page of a history in two pages (see sim/gpu/history.rs).
@group(0) @binding(7) var<storage, read> history_upper: array<ParticleHistory>;
@group(0) @binding(3) var<storage, read_write> deposit: array<atomic<u32>>;
// [2]: baked; the zones' counts after the four (zones.wgsl).
@group(0) @binding(4) var<storage, read_write> counters: array<atomic<u32>>;

// The heightmap's samples as f32 bits (NaN: no data, where no snow is laid).
@group(0) @binding(5) var<storage, read> heights: array<u32>;
// The latest tags, in the particles' order.
@group(0) @binding(6) var<storage, read> tags: array<u32>;

// The rest clock of slot i.
fn rest_of(i: u32) -> f32 {
    if i < arrayLength(&history) {
        return history[i].rest;
    }
    return history_upper[i - arrayLength(&history)].rest;
}

// Footprint radius (m) of a baked particle of radius r: at least its diameter and 1.5 samples,
// at most BAKE_REACH samples.
fn footprint(r: f32) -> f32 {
    return clamp(2.0 * r, 1.5 * sim.terrain_cell, f32(BAKE_REACH) * sim.terrain_cell);
}

// The samples within the footprint of a particle at xz, as the range of sample coordinates lo..=hi.
fn splat_box(xz: vec2<f32>, radius: f32) -> vec4<i32> {
    let lo = max(vec2<i32>(ceil((xz - radius - sim.terrain_origin) / sim.terrain_cell)), vec2<i32>(0));
    let hi = min(vec2<i32>(floor((xz + radius - sim.terrain_origin) / sim.terrain_cell)), vec2<i32>(sim.terrain_dims));
    return vec4<i32>(lo, hi);
}

// The cone weight of sample s for a particle at xz; 0 over a hole.
fn splat_weight(s: vec2<i32>, xz: vec2<f32>, radius: f32) -> f32 {
    let i = u32(s.y) * (sim.terrain_dims.x + 1u) + u32(s.x);
    if (heights[i] & 0x7f800000u) == 0x7f800000u {
        return 0.0;
    }
    let at = sim.terrain_origin + vec2<f32>(s) * sim.terrain_cell;
    return max(1.0 - distance(at, xz) / radius, 0.0);
}

// Adds a particle's `counts` at xz to the deposit: each sample its rounded share, the nearest
// sample with weight the rest. Twin of `bake_splat` in bake.rs.
fn bake_splat(xz: vec2<f32>, radius: f32, counts: u32) {
    let b = splat_box(xz, radius);
    var total = 0.0;
    var best = vec2<i32>(-1);
    var best_w = 0.0;
    for (var z = b.y; z <= b.w; z++) {
        for (var x = b.x; x <= b.z; x++) {
            let w = splat_weight(vec2<i32>(x, z), xz, radius);
            total += w;
            if w > best_w {
                best_w = w;
                best = vec2<i32>(x, z);
            }
        }
    }
    if best.x < 0 {
        return;
    }
    let n = f32(counts);
    var given = 0u;
    for (var z = b.y; z <= b.w; z++) {
        for (var x = b.x; x <= b.z; x++) {
            let s = vec2<i32>(x, z);
            let c = min(u32(round(n * splat_weight(s, xz, radius) / total)), counts - given);
            if any(s != best) && c > 0u {
                atomicAdd(&deposit[u32(z) * (sim.terrain_dims.x + 1u) + u32(x)], c);
                given += c;
            }
        }
    }
    atomicAdd(&deposit[u32(best.y) * (sim.terrain_dims.x + 1u) + u32(best.x)], counts - given);
}

@compute @workgroup_size(256)
fn bake(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = thread_index(wg, num_wg, lid);
    if i >= sim.num_particles {
        return;
    }
    let p = particles[i];
    if !in_grid(p) || rest_of(i) < sim.bake_time || depth_cell(p.pos_radius.xz).x < 0 {
        return;
    }
    bake_splat(p.pos_radius.xz, footprint(p.pos_radius.w), depth_counts(p));
    atomicAdd(&counters[2], 1u);
    count_zone_removal(tags[i], REMOVAL_BAKED);
    particles[i].pos_radius.w = -p.pos_radius.w;
}
