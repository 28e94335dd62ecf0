// Read access to the sorted grid: every cell's first sorted slot (cells.wgsl), so cell c's
// particles are the sorted slots cell_start[c]..cell_start[c + 1].

@group(0) @binding(2) var<storage, read> cell_start: array<u32>;

// The sorted slots of cell c (empty for an empty cell).
fn cell_range(c: u32) -> vec2<u32> {
    return vec2<u32>(cell_start[c], cell_start[c + 1u]);
}

// How many pieces `row_piece` splits the row of cells x−1, x, x+1 around `home` into: one when
// their ids are consecutive (x − 1 and x + 1 do not wrap), else three.
fn row_pieces(home: vec3<i32>) -> u32 {
    let gx = home.x & (i32(sim.grid_dims.x) - 1);
    return select(3u, 1u, gx >= 1 && gx + 1 < i32(sim.grid_dims.x));
}

// Piece `piece` of the row (dy, dz) around `home`: the sorted slots of all three cells at once
// (consecutive ids hold consecutive slots) when the row is one piece, else of cell x − 1 + piece.
// Either way the slots come in the order of cells x − 1, x, x + 1, then by slot: the same
// candidates in the same order as a visit of the three cells one by one (the CPU oracle's).
fn row_piece(home: vec3<i32>, dy: i32, dz: i32, pieces: u32, piece: u32) -> vec2<u32> {
    if pieces == 1u {
        let first = cell_id(home + vec3<i32>(-1, dy, dz));
        return vec2<u32>(cell_start[first], cell_start[first + 3u]);
    }
    return cell_range(cell_id(home + vec3<i32>(i32(piece) - 1, dy, dz)));
}
