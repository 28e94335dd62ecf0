// Triangles of each occupied voxel, written at the voxel's scanned offset: positions
// interpolated along the crossing edges from their lower corner, normals from the field's
// gradient (central differences). Twin of `edge_vertex` in cpu.rs.

struct SurfaceVertex {
    position: vec4<f32>,
    normal: vec4<f32>,
}

@group(0) @binding(2) var<storage, read> field: array<f32>;
@group(0) @binding(3) var<storage, read> table: array<u32>;
@group(0) @binding(4) var<storage, read> voxel_case: array<u32>;
@group(0) @binding(5) var<storage, read> voxel_triangles: array<u32>;
@group(0) @binding(7) var<storage, read> active_voxels: array<u32>;
@group(0) @binding(8) var<storage, read> state: array<u32>;
@group(0) @binding(9) var<storage, read_write> vertices: array<SurfaceVertex>;

// Corners of the twelve edges (lower, upper), as in tables.rs.
const EDGE_A = array<u32, 12>(0u, 2u, 4u, 6u, 0u, 1u, 4u, 5u, 0u, 1u, 2u, 3u);
const EDGE_B = array<u32, 12>(1u, 3u, 5u, 7u, 2u, 3u, 6u, 7u, 4u, 5u, 6u, 7u);

fn gradient(s: vec3<u32>) -> vec3<f32> {
    let d = sample_dims();
    var g = vec3<f32>(0.0);
    for (var k = 0u; k < 3u; k++) {
        var lo = s;
        var hi = s;
        lo[k] = max(s[k], 1u) - 1u;
        hi[k] = min(s[k] + 1u, d[k] - 1u);
        g[k] = (field[sample_index(hi)] - field[sample_index(lo)]) / (f32(hi[k] - lo[k]) * mesher.voxel_size);
    }
    return g;
}

fn edge_vertex(origin: vec3<f32>, base: vec3<u32>, e: u32) -> SurfaceVertex {
    let sa = base + corner_offset(EDGE_A[e]);
    let sb = base + corner_offset(EDGE_B[e]);
    let fa = field[sample_index(sa)];
    let fb = field[sample_index(sb)];
    let t = clamp((mesher.iso - fa) / (fb - fa), 0.0, 1.0);
    let pa = vec3<f32>(sa);
    let pb = vec3<f32>(sb);
    let position = origin + (pa + t * (pb - pa)) * mesher.voxel_size;
    let ga = gradient(sa);
    let gb = gradient(sb);
    var n = -(ga + t * (gb - ga));
    let len = length(n);
    if len > 0.0 {
        n = n / len;
    } else {
        n = vec3<f32>(0.0, 1.0, 0.0);
    }
    return SurfaceVertex(vec4<f32>(position, 1.0), vec4<f32>(n, 0.0));
}

@compute @workgroup_size(256)
fn generate(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = thread_index(wg, num_wg, lid);
    if i >= state[STATE_ACTIVE] {
        return;
    }
    let v = active_voxels[i];
    let case_index = voxel_case[v];
    let first = table[case_index];
    let count = (table[case_index + 1u] - first) / 3u;
    let base = voxel_coord(v);
    let origin = vec3<f32>(bitcast<f32>(state[STATE_ORIGIN]), bitcast<f32>(state[STATE_ORIGIN + 1u]), bitcast<f32>(state[STATE_ORIGIN + 2u]));
    for (var t = 0u; t < count; t++) {
        let tri = voxel_triangles[v] + t;
        if tri >= mesher.max_triangles {
            return;
        }
        for (var k = 0u; k < 3u; k++) {
            vertices[3u * tri + k] = edge_vertex(origin, base, table[CASE_EDGES + first + 3u * t + k]);
        }
    }
}
