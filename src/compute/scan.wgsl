// Exclusive prefix sum of u32s, in place, in blocks of SCAN_BLOCK (256 threads × ITEMS).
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
var<workgroup> totals: array<u32, WORKGROUP_SIZE>;

// Elements of a block each thread scans in sequence.
const ITEMS: u32 = SCAN_BLOCK / WORKGROUP_SIZE;

// A block is loaded (coalesced), each thread scans its run of ITEMS consecutive elements, the
// 256 run totals are scanned across the workgroup, and each run gets its offset: few barriers
// per element, which is what a scan costs where barriers are dear (software Vulkan) and what a
// hardware GPU does not mind.
@compute @workgroup_size(256)
fn scan_blocks(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let block = group_index(wg, num_wg);
    let base = block * SCAN_BLOCK;
    for (var k = 0u; k < ITEMS; k++) {
        let e = base + k * WORKGROUP_SIZE + lid;
        var v = 0u;
        if e < level.len {
            v = data[e];
        }
        temp[k * WORKGROUP_SIZE + lid] = v;
    }
    workgroupBarrier();
    // Exclusive scan of this thread's run, in place; its total.
    var run = 0u;
    for (var k = 0u; k < ITEMS; k++) {
        let v = temp[lid * ITEMS + k];
        temp[lid * ITEMS + k] = run;
        run += v;
    }
    totals[lid] = run;
    workgroupBarrier();
    // Inclusive Hillis–Steele scan of the run totals.
    for (var offset = 1u; offset < WORKGROUP_SIZE; offset = offset << 1u) {
        var t = totals[lid];
        if lid >= offset {
            t += totals[lid - offset];
        }
        workgroupBarrier();
        totals[lid] = t;
        workgroupBarrier();
    }
    let before = totals[lid] - run;
    for (var k = 0u; k < ITEMS; k++) {
        temp[lid * ITEMS + k] += before;
    }
    workgroupBarrier();
    for (var k = 0u; k < ITEMS; k++) {
        let e = base + k * WORKGROUP_SIZE + lid;
        if e < level.len {
            data[e] = temp[k * WORKGROUP_SIZE + lid];
        }
    }
    if lid == WORKGROUP_SIZE - 1u && base < level.len {
        block_sums[block] = totals[WORKGROUP_SIZE - 1u];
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
