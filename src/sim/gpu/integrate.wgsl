// One substep per sorted particle: gather forces, symplectic Euler (Eq. 12) with the velocity
// responses of the terrain and the rigid bodies applied before the position update (so a particle
// held by friction does not creep), removal of particles that left the terrain or stopped being
// finite, then penetration resolution (terrain, then bodies). Reads the sorted copy, writes the
// canonical buffer in sorted order, with each particle's sort key for the next substep's count.

@group(0) @binding(5) var<storage, read_write> particles: array<Particle>;
// The sort keys of `particles` (hash.wgsl's `cell_keys`), as the next substep's hash would
// compute them.
@group(0) @binding(3) var<storage, read_write> cell_keys: array<u32>;
// [0]: removed off the terrain, [1]: removed as non-finite.
@group(0) @binding(6) var<storage, read_write> counters: array<atomic<u32>, 4>;

// Writes particle j after this substep, and its sort key.
fn emit(j: u32, p: Particle) {
    particles[j] = p;
    cell_keys[j] = sort_key(p);
}

// A removed particle keeps its slot with a negative radius.
fn removed(c: vec3<f32>, r: f32, v: vec3<f32>, inv_mass: f32) -> Particle {
    return Particle(vec4<f32>(c, -r), vec4<f32>(v, inv_mass));
}

// One tile (stage.wgsl) per workgroup: its threads stage their candidates together, then each
// steps its particle.
@compute @workgroup_size(STEP_TILE)
fn step(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let j = group_index(wg, num_wg) * STEP_TILE + lid;
    // Past the last slot, a removed placeholder that only takes part in the staging.
    var p = Particle(vec4<f32>(0.0, 0.0, 0.0, -1.0), vec4<f32>(0.0));
    if j < sim.num_particles {
        p = sorted[j];
    }
    var rows: Rows;
    if in_grid(p) {
        rows = rows_of(p.pos_radius.xyz, gather_reach(p.pos_radius.w));
    }
    stage_tile(lid, in_grid(p), &rows);
    if j >= sim.num_particles {
        return;
    }
    let r = p.pos_radius.w;
    let inv_mass = p.vel_inv_mass.w;
    if !is_alive(p) {
        emit(j, p);
        return;
    }
    if !in_grid(p) {
        atomicAdd(&counters[1], 1u);
        emit(j, removed(vec3<f32>(0.0), r, vec3<f32>(0.0), inv_mass));
        return;
    }
    let here_triangle = triangle_under(p.pos_radius.xyz);
    let here = triangle_plane(here_triangle);
    var force: vec3<f32>;
    var rest = 0.0;
    var flow = vec4<f32>(0.0);
    if sim.contact_model == CONTACT_GRANULAR {
        let mine = sorted_values[j];
        // Its spin and rest clock; its contacts are read as its gather meets them.
        let spin_before = spin_in(mine);
        let rest_before = rest_in(mine);
        var sums = gather_granular(j, mine, &rows, p.pos_radius.xyz, p.vel_inv_mass.xyz, r, inv_mass, spin_before);
        force = sums.force;
        if is_terrain(here) {
            add_ground(&sums, ground_support(here, p.pos_radius.xyz, r, inv_mass), r);
        }
        spin_out(j, spin_response(spin_before, sums, inv_mass, r));
        rest = held_rest(rest_before, sums.partner_rest);
        flow = sums.flow;
    } else {
        force = gather_paper(j, &rows, p.pos_radius.xyz, p.vel_inv_mass.xyz, r, &flow);
    }
    // The neighbourhood's mean velocity (the particle counts itself) for the depth-averaged laws.
    var mean_flow = p.vel_inv_mass.xyz;
    if depth_averaged() {
        mean_flow = (p.vel_inv_mass.xyz + flow.xyz) / (1.0 + flow.w);
    }
    var v = p.vel_inv_mass.xyz + (force * inv_mass + sim.gravity) * sim.dt;
    if is_terrain(here) {
        v = terrain_velocity(here, p.pos_radius.xyz, v, p.vel_inv_mass.xyz, mean_flow, r);
    }
    v = bodies_velocity(p.pos_radius.xyz, v, r, inv_mass);
    let c = p.pos_radius.xyz + v * sim.dt;
    if !(finite3(c) && finite3(v)) {
        atomicAdd(&counters[1], 1u);
        emit(j, removed(vec3<f32>(0.0), r, vec3<f32>(0.0), inv_mass));
        return;
    }
    // Most substeps end over the triangle they began over: its plane is already known.
    let there_triangle = triangle_under(c);
    var there = here;
    if any(there_triangle != here_triangle) {
        there = triangle_plane(there_triangle);
    }
    if !is_terrain(there) {
        atomicAdd(&counters[0], 1u);
        emit(j, removed(c, r, v, inv_mass));
        return;
    }
    if sim.contact_model == CONTACT_GRANULAR {
        rest_out(j, rest_time(rest, v));
    }
    emit(j, Particle(vec4<f32>(bodies_project(terrain_project(there, c, r), r), r), vec4<f32>(v, inv_mass)));
}

// A particle's rest clock as its neighbours hold it (s): the least of its own and theirs, so a
// touching group comes to rest as one and bakes in one pass (baking part of it lifts the rest
// onto the new deposit and sets it moving), but never more than REST_HOLD rest times behind its
// own. Twin of `held_rest` in bake.rs.
fn held_rest(own: f32, neighbours: f32) -> f32 {
    return max(min(own, neighbours), own - REST_HOLD * sim.bake_time);
}

// How long a particle moving at v after this substep has been at rest (s), `rest` (held) before
// it. Twin of `rest_time` in bake.rs.
fn rest_time(rest: f32, v: vec3<f32>) -> f32 {
    if dot(v, v) < sim.bake_speed * sim.bake_speed {
        return rest + sim.dt;
    }
    return 0.0;
}
