// This frame's blasts (`SnowBlast`), applied to the canonical particles before the substeps: each
// live particle within a blast's radius gains impulse·(1 − d/radius) N·s away from its centre
// (straight up at the centre). Twin of `blast_push` in cpu.rs.

struct Blast {
    center_radius: vec4<f32>,
    impulse: f32,
    _pad: array<u32, 3>,
}

@group(0) @binding(1) var<storage, read_write> particles: array<Particle>;
@group(0) @binding(2) var<storage, read> blasts: array<Blast>;

fn blast_push(b: Blast, pos: vec3<f32>, inv_mass: f32) -> vec3<f32> {
    let d = pos - b.center_radius.xyz;
    let dist = length(d);
    let r = b.center_radius.w;
    if dist >= r {
        return vec3<f32>(0.0);
    }
    var dir = vec3<f32>(0.0, 1.0, 0.0);
    if dist > 1e-6 {
        dir = d / dist;
    }
    return dir * (b.impulse * (1.0 - dist / r) * inv_mass);
}

@compute @workgroup_size(256)
fn blast(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = thread_index(wg, num_wg, lid);
    if i >= sim.num_particles {
        return;
    }
    let p = particles[i];
    if !is_alive(p) {
        return;
    }
    var v = p.vel_inv_mass.xyz;
    for (var k = 0u; k < arrayLength(&blasts); k++) {
        v += blast_push(blasts[k], p.pos_radius.xyz, p.vel_inv_mass.w);
    }
    particles[i].vel_inv_mass = vec4<f32>(v, p.vel_inv_mass.w);
}
