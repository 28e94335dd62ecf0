// Contact forces, gathered over the 27 cells around a particle: the paper's law (Eqs. 3–11) or the
// granular law (granular.md §1) with spin, rolling resistance and per-contact history. Each
// particle sums its own force and writes its own history, so no atomics are needed. Twin of
// `contact_force`, `granular_force`, `RollingSums`, `spin_response` and `gather_force` in cpu.rs.

@group(0) @binding(1) var<storage, read> sorted: array<Particle>;
// The sorted values: sorted_values[k] is the slot particle k had in the previous substep's order.
@group(0) @binding(13) var<storage, read> sorted_values: array<u32>;
// The granular history in the previous substep's order (read) and in this one's (written).
@group(0) @binding(14) var<storage, read> history_in: array<ParticleHistory>;
@group(0) @binding(15) var<storage, read_write> history_out: array<ParticleHistory>;
// A history in two pages (see sim/gpu/history.rs) has the slots past the first page here.
@group(0) @binding(19) var<storage, read> history_in_upper: array<ParticleHistory>;
@group(0) @binding(20) var<storage, read_write> history_out_upper: array<ParticleHistory>;

// Whether the step reads a granular history in two pages: a slot below the first page's length
// lies in history_in / history_out, the others in the upper pages. A pipeline constant, so that
// the step without pages has no branch at its accesses.
override HISTORY_PAGED: bool = false;

// The slots of each first page.
fn first_page() -> u32 {
    return arrayLength(&history_in);
}

// The partner id of entry e of slot i in the last history.
fn partner_in(i: u32, e: u32) -> u32 {
    if !HISTORY_PAGED || i < first_page() {
        return history_in[i].contacts[e].partner;
    }
    return history_in_upper[i - first_page()].contacts[e].partner;
}

// ξ of entry e of slot i in the last history.
fn xi_in(i: u32, e: u32) -> array<f32, 3> {
    if !HISTORY_PAGED || i < first_page() {
        return history_in[i].contacts[e].xi;
    }
    return history_in_upper[i - first_page()].contacts[e].xi;
}

// The spin of slot i in the last history.
fn spin_in(i: u32) -> vec3<f32> {
    if !HISTORY_PAGED || i < first_page() {
        return history_in[i].spin;
    }
    return history_in_upper[i - first_page()].spin;
}

// The rest clock of slot i in the last history.
fn rest_in(i: u32) -> f32 {
    if !HISTORY_PAGED || i < first_page() {
        return history_in[i].rest;
    }
    return history_in_upper[i - first_page()].rest;
}

// Sets entry e of slot j in the new history.
fn contact_out(j: u32, e: u32, entry: ContactSlot) {
    if !HISTORY_PAGED || j < first_page() {
        history_out[j].contacts[e] = entry;
    } else {
        history_out_upper[j - first_page()].contacts[e] = entry;
    }
}

// Empties entry e of slot j in the new history: its id alone (its ξ is never read).
fn empty_out(j: u32, e: u32) {
    if !HISTORY_PAGED || j < first_page() {
        history_out[j].contacts[e].partner = 0u;
    } else {
        history_out_upper[j - first_page()].contacts[e].partner = 0u;
    }
}

// Sets the spin of slot j in the new history.
fn spin_out(j: u32, spin: vec3<f32>) {
    if !HISTORY_PAGED || j < first_page() {
        history_out[j].spin = spin;
    } else {
        history_out_upper[j - first_page()].spin = spin;
    }
}

// Sets the rest clock of slot j in the new history.
fn rest_out(j: u32, rest: f32) {
    if !HISTORY_PAGED || j < first_page() {
        history_out[j].rest = rest;
    } else {
        history_out_upper[j - first_page()].rest = rest;
    }
}

// Where a (centre pa, radius ra) touches b (centre and radius b): (unit normal n from b to a,
// centre distance), or a negative distance when they do not touch (or coincide). Twin of
// `touching` in cpu.rs. The gathers read a candidate's position first and the rest of it only
// when it touches, so most candidates cost 16 bytes, not 32.
fn touching(pa: vec3<f32>, ra: f32, b: vec4<f32>) -> vec4<f32> {
    let d = pa - b.xyz;
    let dist2 = dot(d, d);
    let reach = ra + b.w;
    if !(dist2 < reach * reach && dist2 > 1e-12) {
        return vec4<f32>(-1.0);
    }
    let dist = sqrt(dist2);
    return vec4<f32>(d / dist, dist);
}

// Force on a from b, the particle at sorted slot k whose centre and radius are `b` (N): spring
// k·δ·n, damping μ·Δv, shear α·Δv_t, attraction −β·d.
fn contact_force(pa: vec3<f32>, va: vec3<f32>, ra: f32, k: u32, b: vec4<f32>) -> vec3<f32> {
    let t = touching(pa, ra, b);
    if t.w < 0.0 {
        return vec3<f32>(0.0);
    }
    let n = t.xyz;
    let dist = t.w;
    let d = pa - b.xyz;
    let reach = ra + b.w;
    let dv = sorted[k].vel_inv_mass.xyz - va;
    let dv_t = dv - dot(dv, n) * n;
    return sim.spring * (reach - dist) * n + sim.damping * dv + sim.shear * dv_t - sim.attraction * d;
}

// What a particle's granular contacts add up to: force (N), torque (N·m), what resists its
// rolling: the budget Σ μ_r·r_eff·F_n (N·m), Σ F_n·ω_partner and Σ F_n (N), the least rest
// time of a neighbour within NEIGHBOUR_REACH in the last substep (s), and their velocities'
// sum with their count (see `flow_of`). Twin of the gather's sums and `RollingSums` in cpu.rs.
struct GranularSums {
    force: vec3<f32>,
    torque: vec3<f32>,
    budget: f32,
    weighted_spin: vec3<f32>,
    weight: f32,
    partner_rest: f32,
    flow: vec4<f32>,
}

// Whether a particle at pa of radius ra and one at pb.xyz of radius pb.w lie within
// NEIGHBOUR_REACH of each other (twin of `within_reach` in cpu.rs).
fn within_reach(pa: vec3<f32>, ra: f32, pb: vec4<f32>) -> bool {
    let d = pa - pb.xyz;
    let reach = NEIGHBOUR_REACH * (ra + pb.w);
    return dot(d, d) < reach * reach;
}

// μ_r·r_eff·F_n, r_eff = ra·rb/(ra + rb): the same bits from either side of a pair (twin of
// `rolling_budget` in cpu.rs).
fn rolling_budget(f_n: f32, ra: f32, rb: f32) -> f32 {
    return sim.rolling_friction * (ra * rb / (ra + rb)) * f_n;
}

// For the depth-averaged laws, what the particle at sorted slot k (position pb) adds to a's
// neighbourhood flow (xyz: its velocity, w: one) when it lies within NEIGHBOUR_REACH of a, for
// the basal friction's column velocity (the step adds a's own); else nothing. Twin of the
// `add_flow` closure in `CpuSim::gather_force`.
fn flow_of(pa: vec3<f32>, ra: f32, k: u32, pb: vec4<f32>) -> vec4<f32> {
    if depth_averaged() && within_reach(pa, ra, pb) {
        return vec4<f32>(sorted[k].vel_inv_mass.xyz, 1.0);
    }
    return vec4<f32>(0.0);
}

// ξ of the entry for `partner` (slot + 1) in the last history of the particle at slot `owner`,
// with 1 in w, or 0 where it has none. Entries fill from the front, so the first empty one ends
// them, and a partner has one entry at most: the search reads from `*cursor` (at most the entries'
// count) to the end, then from the front up to `*cursor`, and leaves `*cursor` just past the entry
// found. Each id it reads is a load the traffic model counts; twin of `find_remembered` in
// cpu/mod.rs.
fn remembered_xi(owner: u32, partner: u32, cursor: ptr<function, u32>) -> vec4<f32> {
    var found = CONTACT_SLOTS;
    for (var e = *cursor; e < CONTACT_SLOTS; e++) {
        let id = partner_in(owner, e);
        if id == partner {
            found = e;
            break;
        }
        if id == 0u {
            break;
        }
    }
    for (var e = 0u; found == CONTACT_SLOTS && e < *cursor; e++) {
        if partner_in(owner, e) == partner {
            found = e;
        }
    }
    if found == CONTACT_SLOTS {
        return vec4<f32>(0.0);
    }
    *cursor = found + 1u;
    let x = xi_in(owner, found);
    return vec4<f32>(x[0], x[1], x[2], 1.0);
}

// Granular contact of a (spin wa) with the particle b at sorted slot k (centre and radius pb): normal spring–dashpot
// clamped at zero, tangential spring on the contact's displacement ξ with a dashpot, on the
// contact point's velocity (spins included), capped at μ_p·F_n (sliding rescales ξ to the cap),
// cohesion −β·d. Adds to `sums`; records ξ in a's new history at slot j where a owns the contact
// (j < k: the lower slot remembers it, see `ContactSlot` in layout.rs), from the last substep's
// history, where a had slot `mine`. `kept` is how many new entries are written, `cursor` where the
// search of a's own entries starts (`remembered_xi`; twin of `search_contact` in cpu/mod.rs).
fn granular_force(
    j: u32,
    mine: u32,
    pa: vec3<f32>,
    va: vec3<f32>,
    wa: vec3<f32>,
    ra: f32,
    inv_ma: f32,
    k: u32,
    pb: vec4<f32>,
    kept: ptr<function, u32>,
    cursor: ptr<function, u32>,
    sums: ptr<function, GranularSums>,
) {
    let clock = reads_neighbourhood() && within_reach(pa, ra, pb);
    (*sums).flow += flow_of(pa, ra, k, pb);
    let t = touching(pa, ra, pb);
    if !clock && t.w < 0.0 {
        return;
    }
    // The partner's slot in the last substep's order, read once for its clock and its contact.
    let before = sorted_values[k];
    if clock {
        (*sums).partner_rest = min((*sums).partner_rest, rest_in(before));
    }
    if t.w < 0.0 {
        return;
    }
    let b = Particle(pb, sorted[k].vel_inv_mass);
    let n = t.xyz;
    let dist = t.w;
    let d = pa - pb.xyz;
    let rb = pb.w;
    let reach = ra + rb;
    let wb = spin_in(before);
    let v = va - b.vel_inv_mass.xyz - cross(ra * wa + rb * wb, n);
    let vn = dot(v, n);
    let vt = v - vn * n;
    let eta_n = 2.0 * sim.damping_ratio * sqrt(sim.spring / (inv_ma + b.vel_inv_mass.w));
    let f_n = max(sim.spring * (reach - dist) - eta_n * vn, 0.0);
    // The contact's displacement from the last substep, from its owner then (negated where
    // that was b), turned into the current tangent plane.
    var xi = vec3<f32>(0.0);
    if mine < before {
        let found = remembered_xi(mine, before + 1u, cursor);
        if found.w > 0.0 {
            xi = found.xyz;
        }
    } else {
        var start = 0u;
        let found = remembered_xi(before, mine + 1u, &start);
        if found.w > 0.0 {
            xi = -found.xyz;
        }
    }
    let len = length(xi);
    xi -= dot(xi, n) * n;
    let turned = length(xi);
    if turned > 0.0 {
        xi *= len / turned;
    }
    xi += vt * sim.dt;
    let k_t = sim.tangential_ratio * sim.spring;
    let eta_t = TANGENTIAL_DAMPING * eta_n;
    var f_t = -k_t * xi - eta_t * vt;
    let cap = sim.particle_friction * f_n;
    let f_t_len = length(f_t);
    if f_t_len > cap {
        f_t *= cap / f_t_len;
        xi = -(f_t + eta_t * vt) / k_t;
    }
    if j < k && *kept < CONTACT_SLOTS {
        // ξ's zeros stored as +0, as the CPU path stores them.
        xi += vec3<f32>(0.0);
        contact_out(j, *kept, ContactSlot(k + 1u, array<f32, 3>(xi.x, xi.y, xi.z)));
        *kept += 1u;
    }
    (*sums).force += f_n * n + f_t - sim.attraction * d;
    (*sums).torque += -ra * cross(n, f_t);
    (*sums).budget += rolling_budget(f_n, ra, rb);
    (*sums).weighted_spin += f_n * wb;
    (*sums).weight += f_n;
}

// Adds the ground under a particle of radius r bearing `support` N (its spin is zero); twin of
// `RollingSums::add_ground` in cpu.rs.
fn add_ground(sums: ptr<function, GranularSums>, support: f32, r: f32) {
    (*sums).budget += sim.rolling_friction * r * support;
    (*sums).weight += support;
}

// The spin after this substep (twin of `spin_response` in cpu.rs): the torque's angular
// acceleration (I = 2/5·m·r²), then rolling resistance as a Coulomb slider taking up to
// budget·Δt/I off the spin relative to the mean of the particle's own spin and its partners'
// F_n-weighted mean spin (the ground's is zero), all from the last substep.
fn spin_response(spin: vec3<f32>, sums: GranularSums, inv_mass: f32, r: f32) -> vec3<f32> {
    let inv_inertia = 2.5 * inv_mass / (r * r);
    let trial = spin + sums.torque * (inv_inertia * sim.dt);
    if sums.weight <= 0.0 {
        return trial;
    }
    let reference = 0.5 * (spin + sums.weighted_spin / sums.weight);
    let relative = trial - reference;
    let len = length(relative);
    let stop = sums.budget * inv_inertia * sim.dt;
    if len <= stop {
        return reference;
    }
    return reference + relative * ((len - stop) / len);
}

// Whether the gathers read a particle's neighbourhood (NEIGHBOUR_REACH) besides its contacts:
// for a depth-averaged law's column velocity, and for the granular rest clocks while baking
// counts rest (else every clock is 0 after the substep whatever its neighbours'). Twin of
// `reads_neighbourhood` in cpu/mod.rs.
fn reads_neighbourhood() -> bool {
    return depth_averaged() || (sim.contact_model == CONTACT_GRANULAR && sim.bake_speed > 0.0);
}

// The largest distance (m) at which a particle of radius ra meets another under the contact
// law (the largest radius is half a cell): the contact's, or the neighbourhood's where the
// gathers read it. Twin of `gather_reach` in cpu/mod.rs.
fn gather_reach(ra: f32) -> f32 {
    return select(1.0, NEIGHBOUR_REACH, reads_neighbourhood()) * (ra + 0.5 * sim.cell_size);
}

// Total force of the paper's law on the particle at sorted slot j and pa, over the 27 cells
// around it (z, then y, then x; within a cell by sorted slot) that lie within its reach, read as
// up to 9 rows of up to three cells (`rows`, from `rows_of` after `stage_tile`); adds the
// neighbourhood's velocities to `flow` (see `flow_of`). The cells skipped hold no particle that
// would add anything, and the particle itself, which would add exactly zero, is skipped too.
fn gather_paper(j: u32, rows: ptr<function, Rows>, pa: vec3<f32>, va: vec3<f32>, ra: f32, flow: ptr<function, vec4<f32>>) -> vec3<f32> {
    var force = vec3<f32>(0.0);
    for (var r = 0u; r < 9u; r++) {
        for (var piece = 0u; piece < piece_count(rows, r); piece++) {
            let at = piece_of(rows, r, piece);
            for (var k = at.range.x; k < at.range.y; k++) {
                if k == j {
                    continue;
                }
                let pb = candidate(at, k);
                force += contact_force(pa, va, ra, k, pb);
                *flow += flow_of(pa, ra, k, pb);
            }
        }
    }
    return force;
}

// The granular sums of the particle at sorted slot j over the same cells in the same order (itself
// skipped), and its new history's contacts (those it owns, up to CONTACT_SLOTS, the rest
// emptied; the step writes its spin), from its spin `wa` and history in the last substep, in
// which it had slot `mine`. The two laws have a loop
// each so that the paper's pays nothing for the granular one's state.
fn gather_granular(j: u32, mine: u32, rows: ptr<function, Rows>, pa: vec3<f32>, va: vec3<f32>, ra: f32, inv_ma: f32, wa: vec3<f32>) -> GranularSums {
    var kept = 0u;
    var cursor = 0u;
    var sums = GranularSums(vec3<f32>(0.0), vec3<f32>(0.0), 0.0, vec3<f32>(0.0), 0.0, 3.4e38, vec4<f32>(0.0));
    for (var r = 0u; r < 9u; r++) {
        for (var piece = 0u; piece < piece_count(rows, r); piece++) {
            let at = piece_of(rows, r, piece);
            for (var k = at.range.x; k < at.range.y; k++) {
                if k == j {
                    continue;
                }
                granular_force(j, mine, pa, va, wa, ra, inv_ma, k, candidate(at, k), &kept, &cursor, &sums);
            }
        }
    }
    // An empty entry is its partner id alone: its ξ is never read (see `ContactSlot`).
    for (var e = kept; e < CONTACT_SLOTS; e++) {
        empty_out(j, e);
    }
    return sums;
}
