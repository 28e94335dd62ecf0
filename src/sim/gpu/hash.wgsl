// Cell hash (Eqs. 1–2): one (cell id, particle index) pair per particle slot; also clears the flow
// depth field around each particle.
// Removed (and non-finite) particles get key `num_cells`, so the sort moves them behind every live one.

@group(0) @binding(1) var<storage, read> particles: array<Particle>;
@group(0) @binding(2) var<storage, read_write> keys: array<u32>;
@group(0) @binding(3) var<storage, read_write> values: array<u32>;
// The flow depth field (counts of DEPTH_QUANTUM per terrain cell), built only for the
// depth-averaged laws: zeroed here around every particle, summed in cells.wgsl, read by the step.
// Cells no particle is near keep stale counts that nothing reads.
@group(0) @binding(4) var<storage, read_write> depth: array<atomic<u32>>;

@compute @workgroup_size(256)
fn hash(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = thread_index(wg, num_wg, lid);
    if i >= sim.num_particles {
        return;
    }
    let p = particles[i];
    var key = sim.num_cells;
    if in_grid(p) {
        key = cell_id(cell_coord(p.pos_radius.xyz));
    }
    if in_grid(p) && depth_averaged() {
        let c = depth_cell(p.pos_radius.xz);
        for (var dz = -1; dz <= 1; dz++) {
            for (var dx = -1; dx <= 1; dx++) {
                let k = depth_index(c + vec2<i32>(dx, dz));
                if c.x >= 0 && k >= 0 {
                    atomicStore(&depth[k], 0u);
                }
            }
        }
    }
    keys[i] = key;
    values[i] = i;
}
