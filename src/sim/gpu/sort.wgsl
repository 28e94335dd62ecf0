// One pass of a stable LSD radix sort of (key, value) pairs, 4-bit digits, tiles of 256.
//  count:   per-tile digit histogram, stored digit-major: histogram[digit * num_tiles + tile]
//  (scan.wgsl turns the histogram into exclusive offsets)
//  scatter: each element goes to offset[digit][tile] + its rank among equal digits in the tile.

struct SortUniform {
    num_keys: u32,
    num_tiles: u32,
    shift: u32,
    _pad: u32,
}

@group(0) @binding(0) var<uniform> pass_info: SortUniform;
@group(0) @binding(1) var<storage, read> keys_in: array<u32>;
@group(0) @binding(2) var<storage, read> values_in: array<u32>;
@group(0) @binding(3) var<storage, read_write> keys_out: array<u32>;
@group(0) @binding(4) var<storage, read_write> values_out: array<u32>;
@group(0) @binding(5) var<storage, read_write> histogram: array<u32>;

var<workgroup> tile_counts: array<atomic<u32>, RADIX>;
var<workgroup> tile_digits: array<u32, WORKGROUP_SIZE>;
// Sixteen 8-bit counters per slot, packed four to a u32.
var<workgroup> prefix: array<vec4<u32>, WORKGROUP_SIZE>;

fn digit_of(key: u32) -> u32 {
    return (key >> pass_info.shift) & (RADIX - 1u);
}

fn one_hot(d: u32) -> vec4<u32> {
    var v = vec4<u32>(0u);
    if d < RADIX {
        v[d / 4u] = 1u << ((d % 4u) * 8u);
    }
    return v;
}

@compute @workgroup_size(256)
fn count(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let tile = group_index(wg, num_wg);
    if lid < RADIX {
        atomicStore(&tile_counts[lid], 0u);
    }
    workgroupBarrier();
    let i = tile * WORKGROUP_SIZE + lid;
    if tile < pass_info.num_tiles && i < pass_info.num_keys {
        atomicAdd(&tile_counts[digit_of(keys_in[i])], 1u);
    }
    workgroupBarrier();
    if tile < pass_info.num_tiles && lid < RADIX {
        histogram[lid * pass_info.num_tiles + tile] = atomicLoad(&tile_counts[lid]);
    }
}

@compute @workgroup_size(256)
fn scatter(
    @builtin(workgroup_id) wg: vec3<u32>,
    @builtin(num_workgroups) num_wg: vec3<u32>,
    @builtin(local_invocation_index) lid: u32,
) {
    let tile = group_index(wg, num_wg);
    let i = tile * WORKGROUP_SIZE + lid;
    let valid = tile < pass_info.num_tiles && i < pass_info.num_keys;
    var key = 0u;
    var digit = RADIX;
    if valid {
        key = keys_in[i];
        digit = digit_of(key);
    }
    tile_digits[lid] = digit;
    workgroupBarrier();
    // Exclusive per-digit counts: slot lid starts with the previous element's one-hot.
    var acc = vec4<u32>(0u);
    if lid > 0u {
        acc = one_hot(tile_digits[lid - 1u]);
    }
    prefix[lid] = acc;
    workgroupBarrier();
    for (var offset = 1u; offset < WORKGROUP_SIZE; offset = offset << 1u) {
        var v = prefix[lid];
        if lid >= offset {
            v = v + prefix[lid - offset];
        }
        workgroupBarrier();
        prefix[lid] = v;
        workgroupBarrier();
    }
    if valid {
        let rank = (prefix[lid][digit / 4u] >> ((digit % 4u) * 8u)) & 0xffu;
        let dst = histogram[digit * pass_info.num_tiles + tile] + rank;
        keys_out[dst] = key;
        values_out[dst] = values_in[i];
    }
}
