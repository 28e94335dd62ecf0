// Particle tags carried through a substep's reorder: the particle in slot j after the substep
// was in slot sorted_values[j] before it, so its tag (a u32 the caller gave it, such as the order
// it was added in) moves with it. Runs after the step, with the history's parity, and counts the
// particles the step removed under their tag's zone. Twin of the tag permutation and the zone
// counts in `CpuSim::step`.

@group(0) @binding(1) var<storage, read> sorted_values: array<u32>;
@group(0) @binding(2) var<storage, read> tags_in: array<u32>;
@group(0) @binding(3) var<storage, read_write> tags_out: array<u32>;
// The particles before the step (in its order) and after it.
@group(0) @binding(4) var<storage, read> sorted: array<Particle>;
@group(0) @binding(5) var<storage, read> particles: array<Particle>;
@group(0) @binding(6) var<storage, read_write> counters: array<atomic<u32>>;

@compute @workgroup_size(256)
fn carry_tags(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let j = thread_index(wg, num_wg, lid);
    if j >= sim.num_particles {
        return;
    }
    let tag = tags_in[sorted_values[j]];
    tags_out[j] = tag;
    if sorted[j].pos_radius.w > 0.0 && particles[j].pos_radius.w <= 0.0 {
        // The step zeroes the state of a particle it removes as non-finite and keeps that of one
        // that left the terrain: finite, and all zero only for a particle exactly at rest, which
        // does not leave the terrain.
        let after = particles[j];
        let zeroed = all(after.pos_radius.xyz == vec3<f32>(0.0)) && all(after.vel_inv_mass.xyz == vec3<f32>(0.0));
        count_zone_removal(tag, select(REMOVAL_OUTSIDE, REMOVAL_NON_FINITE, zeroed));
    }
}
