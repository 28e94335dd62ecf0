// The step's tile staging: a workgroup of the step is a tile of STEP_TILE consecutive sorted
// slots. Before they gather, its threads load the positions of every slot their gathers can visit
// into workgroup memory, once, and read them there instead of from storage. Each row piece of a
// gather has a key (`stage_key`); per key the tile stages the slots from the least start to the
// greatest end of its particles' pieces, those intervals merged where they overlap. Particles
// sorted by cell make each interval hug the tile, so a tile loads a few slots a particle where
// its gathers visit ~25 candidates each. Where the merged intervals (runs) hold more than
// STAGED_SLOTS the tile stages its runs shortest first while they fit and reads the pieces of the
// others from storage. The candidates and their order are the same either way, and so are the
// forces, bit for bit. Twin of `sim::cpu::staging` (which the traffic model counts with).

// Whether the step stages (set per adapter when the pipeline is made, see `Kernels`): on a CPU
// adapter the staging only adds work, as one thread runs a whole workgroup.
override STAGE_CANDIDATES: bool = true;

// The staged positions (`pos_radius` of the sorted slots).
var<workgroup> staged: array<vec4<f32>, STAGED_SLOTS>;
// Per key: the least first slot and the greatest end of the tile's pieces.
var<workgroup> stage_lo: array<atomic<u32>, STAGE_KEYS>;
var<workgroup> stage_hi: array<atomic<u32>, STAGE_KEYS>;
// The shift of a key whose pieces are read from storage.
const UNSTAGED: u32 = 0xffffffffu;
// Per key: slot k of the key's pieces is staged at staged[k - stage_shift[key]] (or UNSTAGED).
// A run's shift, its first slot less the staged slots of the runs before it, is at most that slot.
var<workgroup> stage_shift: array<u32, STAGE_KEYS>;
// The staged runs: (first slot, its index in `staged`), in slot order.
var<workgroup> stage_runs: array<vec2<u32>, STAGE_KEYS>;
var<workgroup> stage_run_count: u32;
// Slots staged.
var<workgroup> staged_len: u32;

// A particle's 27-cell neighbourhood as the gathers read it: its cell, the span of cells within
// reach and whether its rows are contiguous (`rows_contiguous`); and where they are and the tile
// stages, each row's slots (its one piece) as the staging read them from the cell table, held for
// the gather instead of read again.
struct Rows {
    home: vec3<i32>,
    span: Span,
    contiguous: bool,
    held: bool,
    ranges: array<vec2<u32>, 9>,
}

// One piece of a row: its sorted slots, its key's shift, and whether the tile staged it.
struct Piece {
    range: vec2<u32>,
    shift: u32,
    staged: bool,
}

// Row r of the 9 (z, then y): its offsets.
fn row_dy(r: u32) -> i32 {
    return i32(r % 3u) - 1;
}

fn row_dz(r: u32) -> i32 {
    return i32(r / 3u) - 1;
}

// 1 where cell coordinate c (wrapped) lies outside [0, dim).
fn wraps(c: i32, dim: u32) -> u32 {
    return u32(c < 0 || c >= i32(dim));
}

// The key of row r's pieces around `home`: the row, then whether it wraps in y, in z, and (for a
// piece of one cell at offset dx of a row that is not contiguous) in x. Twin of the key of
// `for_each_keyed_row_piece` in cpu/mod.rs.
fn stage_key(home: vec3<i32>, r: u32, dx: i32) -> u32 {
    let g = vec3<i32>(wrapped_cell(home));
    let d = sim.grid_dims;
    return r * 8u + wraps(g.y + row_dy(r), d.y) * 4u + wraps(g.z + row_dz(r), d.z) * 2u + wraps(g.x + dx, d.x);
}

// The rows of a particle at p whose gathers reach `reach` m.
fn rows_of(p: vec3<f32>, reach: f32) -> Rows {
    let home = cell_coord(p);
    return Rows(home, span_of(p, home, reach), rows_contiguous(home), false, array<vec2<u32>, 9>());
}

// How many pieces row r has (`row_pieces`).
fn piece_count(rows: ptr<function, Rows>, r: u32) -> u32 {
    return row_pieces(row_span((*rows).span, row_dy(r), row_dz(r)), (*rows).contiguous);
}

// The slots of piece `piece` of row r (`row_piece`) and its key (`stage_key`).
fn piece_slots(rows: ptr<function, Rows>, r: u32, piece: u32) -> vec3<u32> {
    let xs = row_span((*rows).span, row_dy(r), row_dz(r));
    let range = row_piece((*rows).home, row_dy(r), row_dz(r), xs, (*rows).contiguous, piece);
    let dx = select(xs.x + i32(piece), 0, (*rows).contiguous);
    return vec3<u32>(range, stage_key((*rows).home, r, dx));
}

// Piece `piece` of row r, as the gather reads it after `stage_tile`.
fn piece_of(rows: ptr<function, Rows>, r: u32, piece: u32) -> Piece {
    var s = vec3<u32>((*rows).ranges[r], stage_key((*rows).home, r, 0));
    if !(*rows).held {
        s = piece_slots(rows, r, piece);
    }
    let shift = stage_shift[s.z];
    return Piece(s.xy, shift, STAGE_CANDIDATES && shift != UNSTAGED);
}

// The centre and radius of the candidate at sorted slot k of `piece`.
fn candidate(piece: Piece, k: u32) -> vec4<f32> {
    if piece.staged {
        return staged[k - piece.shift];
    }
    return sorted[k].pos_radius;
}

// Stages the tile's candidates: called by every thread of the step's workgroup (uniformly),
// `live` where its particle gathers, with its rows.
fn stage_tile(lid: u32, live: bool, rows: ptr<function, Rows>) {
    if !STAGE_CANDIDATES {
        return;
    }
    for (var key = lid; key < STAGE_KEYS; key += STEP_TILE) {
        atomicStore(&stage_lo[key], 0xffffffffu);
        atomicStore(&stage_hi[key], 0u);
    }
    workgroupBarrier();
    if live {
        for (var r = 0u; r < 9u; r++) {
            for (var piece = 0u; piece < piece_count(rows, r); piece++) {
                let s = piece_slots(rows, r, piece);
                (*rows).ranges[r] = s.xy;
                if s.x < s.y {
                    atomicMin(&stage_lo[s.z], s.x);
                    atomicMax(&stage_hi[s.z], s.y);
                }
            }
        }
        (*rows).held = (*rows).contiguous;
    }
    workgroupBarrier();
    if lid == 0u {
        merge_stage();
    }
    let len = workgroupUniformLoad(&staged_len);
    let runs = stage_run_count;
    for (var e = lid; e < len; e += STEP_TILE) {
        var run = stage_runs[0];
        for (var m = 1u; m < runs && stage_runs[m].y <= e; m++) {
            run = stage_runs[m];
        }
        staged[e] = sorted[e - run.y + run.x].pos_radius;
    }
    workgroupBarrier();
}

// One thread's share of `stage_tile`: sorts the keys' intervals by first slot and merges the
// ones that overlap or touch into runs, then stages the runs shortest first while they fit
// (twin of `sim::cpu::staging::stage_tile`), laid out in slot order, and gives each key its shift
// (UNSTAGED where its run is not staged).
fn merge_stage() {
    var order: array<u32, STAGE_KEYS>;
    var count = 0u;
    for (var key = 0u; key < STAGE_KEYS; key++) {
        let lo = atomicLoad(&stage_lo[key]);
        if lo >= atomicLoad(&stage_hi[key]) {
            continue;
        }
        var t = count;
        while t > 0u && atomicLoad(&stage_lo[order[t - 1u]]) > lo {
            order[t] = order[t - 1u];
            t--;
        }
        order[t] = key;
        count++;
    }
    // The runs in slot order, as (first slot, end) in `stage_runs` until they are placed; each
    // key's run in its shift.
    var runs = 0u;
    for (var t = 0u; t < count; t++) {
        let key = order[t];
        let lo = atomicLoad(&stage_lo[key]);
        let hi = atomicLoad(&stage_hi[key]);
        if runs == 0u || lo > stage_runs[runs - 1u].y {
            stage_runs[runs] = vec2<u32>(lo, hi);
            runs++;
        }
        stage_runs[runs - 1u].y = max(stage_runs[runs - 1u].y, hi);
        stage_shift[key] = runs - 1u;
    }
    // The runs by length (a stable insertion sort, so ties keep slot order), staged while they fit.
    for (var m = 0u; m < runs; m++) {
        let len = run_len(m);
        var t = m;
        while t > 0u && run_len(order[t - 1u]) > len {
            order[t] = order[t - 1u];
            t--;
        }
        order[t] = m;
    }
    var placed: array<u32, STAGE_KEYS>;
    for (var m = 0u; m < runs; m++) {
        placed[m] = UNSTAGED;
    }
    var len = 0u;
    for (var t = 0u; t < runs; t++) {
        let m = order[t];
        if len + run_len(m) > STAGED_SLOTS {
            break;
        }
        len += run_len(m);
        placed[m] = 0u;
    }
    // The staged runs in slot order, as (first slot, its index in `staged`): run m moves to an
    // index at most m, after it is read.
    var staged_runs = 0u;
    var at = 0u;
    for (var m = 0u; m < runs; m++) {
        if placed[m] != UNSTAGED {
            let run = stage_runs[m];
            stage_runs[staged_runs] = vec2<u32>(run.x, at);
            staged_runs++;
            placed[m] = run.x - at;
            at += run.y - run.x;
        }
    }
    for (var key = 0u; key < STAGE_KEYS; key++) {
        if atomicLoad(&stage_lo[key]) < atomicLoad(&stage_hi[key]) {
            stage_shift[key] = placed[stage_shift[key]];
        }
    }
    stage_run_count = staged_runs;
    staged_len = len;
}

// The slots of run m while `merge_stage` holds the runs as (first slot, end).
fn run_len(m: u32) -> u32 {
    return stage_runs[m].y - stage_runs[m].x;
}
