// Read access to the sorted grid: the cell ranges of the last sort and the sorted keys they index.

@group(0) @binding(2) var<storage, read> cell_start: array<u32>;
@group(0) @binding(3) var<storage, read> cell_end: array<u32>;
@group(0) @binding(7) var<storage, read> sorted_keys: array<u32>;

// The sorted slots of cell c; empty for an empty cell, whose entries may be stale (see cells.wgsl).
fn cell_range(c: u32) -> vec2<u32> {
    let start = cell_start[c];
    if start >= sim.num_particles || sorted_keys[start] != c {
        return vec2<u32>(0u);
    }
    return vec2<u32>(start, cell_end[c]);
}
