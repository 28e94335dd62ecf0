// Read access to the sorted grid: every cell's first sorted slot (cells.wgsl), so cell c's
// particles are the sorted slots cell_start[c]..cell_start[c + 1].

@group(0) @binding(2) var<storage, read> cell_start: array<u32>;

// The sorted slots of cell c (empty for an empty cell).
fn cell_range(c: u32) -> vec2<u32> {
    return vec2<u32>(cell_start[c], cell_start[c + 1u]);
}

// What of the 27 cells around a particle at p (in cell `home`) can hold a particle within
// `reach` m of it: the squared gaps, in cells, from p to its cell's lower and upper faces (each
// SPAN_SLACK nearer, see there) and the reach in cells, squared. Twin of `Span` in cpu/mod.rs.
struct Span {
    below: vec3<f32>,
    above: vec3<f32>,
    reach2: f32,
}

fn span_of(p: vec3<f32>, home: vec3<i32>, reach: f32) -> Span {
    let q = p / sim.cell_size;
    let f = q - vec3<f32>(home);
    let aq = abs(q);
    let slack = SPAN_SLACK * (1.0 + max(max(aq.x, aq.y), aq.z));
    let below = max(f - slack, vec3<f32>(0.0));
    let above = max(1.0 - f - slack, vec3<f32>(0.0));
    let r = reach / sim.cell_size;
    return Span(below * below, above * above, r * r);
}

// The cells of the row (dy, dz) around the span's particle that lie within its reach: the x
// offsets lo ..= hi (x and y of the result), lo > hi when none does.
fn row_span(s: Span, dy: i32, dz: i32) -> vec2<i32> {
    let gy = select(select(0.0, s.above.y, dy > 0), s.below.y, dy < 0);
    let gz = select(select(0.0, s.above.z, dz > 0), s.below.z, dz < 0);
    let yz = gy + gz;
    if yz >= s.reach2 {
        return vec2<i32>(1, 0);
    }
    return vec2<i32>(select(0, -1, yz + s.below.x < s.reach2), select(0, 1, yz + s.above.x < s.reach2));
}

// Whether the cells x − 1, x, x + 1 of every row around `home` have consecutive ids (x − 1 and
// x + 1 do not wrap).
fn rows_contiguous(home: vec3<i32>) -> bool {
    let gx = home.x & (i32(sim.grid_dims.x) - 1);
    return gx >= 1 && gx + 1 < i32(sim.grid_dims.x);
}

// How many pieces `row_piece` splits the cells `xs` (from `row_span`) of a row into: none when
// it is empty, one when their ids are consecutive, else one per cell.
fn row_pieces(xs: vec2<i32>, contiguous: bool) -> u32 {
    if xs.x > xs.y {
        return 0u;
    }
    return select(u32(xs.y - xs.x + 1), 1u, contiguous);
}

// Piece `piece` of the cells `xs` of the row (dy, dz) around `home`: the sorted slots of all of
// them at once (consecutive ids hold consecutive slots) when contiguous, else of cell
// x + xs.x + piece. Either way the slots come in the order of the cells, then by slot: the same
// candidates in the same order as a visit of the cells one by one (the CPU oracle's).
fn row_piece(home: vec3<i32>, dy: i32, dz: i32, xs: vec2<i32>, contiguous: bool, piece: u32) -> vec2<u32> {
    if contiguous {
        let first = cell_id(home + vec3<i32>(-1, dy, dz));
        return vec2<u32>(cell_start[first + u32(xs.x + 1)], cell_start[first + u32(xs.y + 2)]);
    }
    return cell_range(cell_id(home + vec3<i32>(xs.x + i32(piece), dy, dz)));
}
