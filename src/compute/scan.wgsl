// Exclusive prefix sum of u32s, in place, in blocks of SCAN_BLOCK (256 threads × ITEMS), reduce
// then scan: every element is read twice and written once.
//  reduce_blocks: writes each block's total to block_sums[block]
//  scan_blocks:   scans each block, adding its block's offset (block_sums[block], already
//                 scanned) where the level has offsets

struct ScanUniform {
    len: u32,
    // 1 where block_sums holds each block's offset (every level but the top one).
    offsets: u32,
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

// Element k·WORKGROUP_SIZE + lid of the block that starts at `base` (so a workgroup's loads are
// coalesced), 0 past the level's end.
fn element(base: u32, k: u32, lid: u32) -> u32 {
    let e = base + k * WORKGROUP_SIZE + lid;
    if e < level.len {
        return data[e];
    }
    return 0u;
}

// Each block's total: each thread sums its ITEMS elements, then the 256 sums are halved in a
// tree.
@compute @workgroup_size(256)
fn reduce_blocks(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let block = group_index(wg, num_wg);
    let base = block * SCAN_BLOCK;
    var run = 0u;
    for (var k = 0u; k < ITEMS; k++) {
        run += element(base, k, lid);
    }
    totals[lid] = run;
    workgroupBarrier();
    for (var half = WORKGROUP_SIZE / 2u; half > 0u; half = half >> 1u) {
        if lid < half {
            totals[lid] += totals[lid + half];
        }
        workgroupBarrier();
    }
    if lid == 0u && base < level.len {
        block_sums[block] = totals[0];
    }
}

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
        temp[k * WORKGROUP_SIZE + lid] = element(base, k, lid);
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
    var before = totals[lid] - run;
    if level.offsets != 0u {
        before += block_sums[block];
    }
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
}
