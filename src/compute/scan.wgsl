// Exclusive prefix sum of u32s, in place, in blocks of 512 (256 threads × 2).
//  scan_blocks:    scans each block, writes its total to block_sums[block]
//  add_block_sums: adds the (already scanned) block_sums back to every element

struct ScanUniform {
    len: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(0) @binding(0) var<uniform> level: ScanUniform;
@group(0) @binding(1) var<storage, read_write> data: array<u32>;
@group(0) @binding(2) var<storage, read_write> block_sums: array<u32>;

var<workgroup> temp: array<u32, SCAN_BLOCK>;

@compute @workgroup_size(256)
fn scan_blocks(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let block = group_index(wg, num_wg);
    let a = block * SCAN_BLOCK + lid;
    let b = a + WORKGROUP_SIZE;
    var va = 0u;
    var vb = 0u;
    if a < level.len {
        va = data[a];
    }
    if b < level.len {
        vb = data[b];
    }
    temp[lid] = va;
    temp[lid + WORKGROUP_SIZE] = vb;
    workgroupBarrier();
    for (var offset = 1u; offset < SCAN_BLOCK; offset = offset << 1u) {
        var sa = temp[lid];
        var sb = temp[lid + WORKGROUP_SIZE];
        if lid >= offset {
            sa = sa + temp[lid - offset];
        }
        if lid + WORKGROUP_SIZE >= offset {
            sb = sb + temp[lid + WORKGROUP_SIZE - offset];
        }
        workgroupBarrier();
        temp[lid] = sa;
        temp[lid + WORKGROUP_SIZE] = sb;
        workgroupBarrier();
    }
    if a < level.len {
        data[a] = temp[lid] - va;
    }
    if b < level.len {
        data[b] = temp[lid + WORKGROUP_SIZE] - vb;
    }
    if lid == WORKGROUP_SIZE - 1u && block * SCAN_BLOCK < level.len {
        block_sums[block] = temp[SCAN_BLOCK - 1u];
    }
}

@compute @workgroup_size(256)
fn add_block_sums(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let i = thread_index(wg, num_wg, lid);
    if i < level.len {
        data[i] = data[i] + block_sums[i / SCAN_BLOCK];
    }
}
