// Particle tags carried through a substep's reorder: the particle in slot j after the substep
// was in slot sorted_values[j] before it, so its tag (a u32 the caller gave it, such as the order
// it was added in) moves with it. Runs after the step, with the history's parity. Twin of the
// tag permutation in `CpuSim::step`.

@group(0) @binding(1) var<storage, read> sorted_values: array<u32>;
@group(0) @binding(2) var<storage, read> tags_in: array<u32>;
@group(0) @binding(3) var<storage, read_write> tags_out: array<u32>;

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
    tags_out[j] = tags_in[sorted_values[j]];
}
