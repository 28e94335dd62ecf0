// Particle–body contacts (rigid bodies: ice slates, obstacles). Twins of `bodies_velocity` and
// `bodies_project` in bodies/contact.rs; layouts twin bodies/layout.rs (checked by a test).

struct Body {
    position: vec3<f32>,
    shape: u32,
    rotation: vec4<f32>,
    linvel: vec3<f32>,
    bound: f32,
    angvel: vec3<f32>,
    radius: f32,
    half_height: f32,
    first_plane: u32,
    num_planes: u32,
    flags: u32,
    friction: f32,
    restitution: f32,
    _pad: vec2<f32>,
}

struct CouplingUniform {
    broad_origin: vec2<f32>,
    broad_cell: f32,
    num_bodies: u32,
    broad_dims: vec2<u32>,
    impulse_quantum: f32,
    _pad: u32,
}

@group(0) @binding(8) var<uniform> coupling: CouplingUniform;
@group(0) @binding(9) var<storage, read> bodies: array<Body>;
@group(0) @binding(10) var<storage, read> body_planes: array<vec4<f32>>;
@group(0) @binding(11) var<storage, read> body_broad: array<u32>;
// Per body: linear xyz, angular xyz, contacts, padding; in quanta of coupling.impulse_quantum.
@group(0) @binding(12) var<storage, read_write> body_impulses: array<atomic<i32>>;

fn quat_rotate(q: vec4<f32>, v: vec3<f32>) -> vec3<f32> {
    let t = 2.0 * cross(q.xyz, v);
    return v + q.w * t + cross(q.xyz, t);
}

// The body indices of the column under p, (first, end); none outside the columns.
fn broad_range(p: vec3<f32>) -> vec2<u32> {
    let f = floor((p.xz - coupling.broad_origin) / coupling.broad_cell);
    let dims = vec2<f32>(coupling.broad_dims);
    if !(f.x >= 0.0 && f.y >= 0.0 && f.x < dims.x && f.y < dims.y) {
        return vec2<u32>(0u);
    }
    let c = vec2<u32>(f);
    let column = c.y * coupling.broad_dims.x + c.x;
    let start = body_broad[2u * column];
    return vec2<u32>(start, start + body_broad[2u * column + 1u]);
}

fn radial(v: vec3<f32>, radius: f32) -> vec4<f32> {
    let l = length(v);
    var n = vec3<f32>(0.0, 1.0, 0.0);
    if l > 0.0 {
        n = v / l;
    }
    return vec4<f32>(n, l - radius);
}

// Outward normal (world, xyz) and signed distance (w) of p from body b's surface.
fn body_distance(b: Body, p: vec3<f32>) -> vec4<f32> {
    let inv = vec4<f32>(-b.rotation.xyz, b.rotation.w);
    let local = quat_rotate(inv, p - b.position);
    var nd = vec4<f32>(0.0, 1.0, 0.0, 3.4e38);
    if b.shape == SHAPE_SPHERE {
        nd = radial(local, b.radius);
    } else if b.shape == SHAPE_CAPSULE {
        nd = radial(local - vec3<f32>(0.0, clamp(local.y, -b.half_height, b.half_height), 0.0), b.radius);
    } else if b.shape == SHAPE_CONVEX {
        nd = vec4<f32>(0.0, 1.0, 0.0, -3.4e38);
        for (var k = 0u; k < b.num_planes; k++) {
            let plane = body_planes[b.first_plane + k];
            let d = dot(plane.xyz, local) - plane.w;
            if d > nd.w {
                nd = vec4<f32>(plane.xyz, d);
            }
        }
        nd.w -= b.radius;
    }
    return vec4<f32>(quat_rotate(b.rotation, nd.xyz), nd.w);
}

fn quantise(x: f32) -> i32 {
    return i32(clamp(round(x / coupling.impulse_quantum), -MAX_CONTACT_QUANTA, MAX_CONTACT_QUANTA));
}

fn add_impulse(body: u32, linear: vec3<f32>, angular: vec3<f32>) {
    let base = 8u * body;
    atomicAdd(&body_impulses[base + 0u], quantise(linear.x));
    atomicAdd(&body_impulses[base + 1u], quantise(linear.y));
    atomicAdd(&body_impulses[base + 2u], quantise(linear.z));
    atomicAdd(&body_impulses[base + 3u], quantise(angular.x));
    atomicAdd(&body_impulses[base + 4u], quantise(angular.y));
    atomicAdd(&body_impulses[base + 5u], quantise(angular.z));
    atomicAdd(&body_impulses[base + 6u], 1);
}

// Velocity response to each touched body, relative to its surface velocity; a dynamic body gets
// the reaction −mΔv (and its moment about the centre of mass).
fn bodies_velocity(pos: vec3<f32>, vel: vec3<f32>, r: f32, inv_mass: f32) -> vec3<f32> {
    var v = vel;
    let range = broad_range(pos);
    for (var k = range.x; k < range.y; k++) {
        let i = body_broad[k];
        let b = bodies[i];
        let to_body = pos - b.position;
        if dot(to_body, to_body) >= (b.bound + r) * (b.bound + r) {
            continue;
        }
        let nd = body_distance(b, pos);
        let n = nd.xyz;
        let dist = nd.w;
        if !(dist < r * CONTACT_SKIN) {
            continue;
        }
        let arm = pos - n * dist - b.position;
        let surface = b.linvel + cross(b.angvel, arm);
        let rel = v - surface;
        let vn = dot(rel, n);
        var vt = rel - vn * n;
        let normal = normal_response(vn, vn, dist - r, b.restitution);
        let speed = length(vt);
        if speed > 0.0 {
            vt *= max(speed - b.friction * normal.y, 0.0) / speed;
        }
        let next = vt + normal.x * n + surface;
        if (b.flags & BODY_DYNAMIC) != 0u {
            let reaction = (v - next) / inv_mass;
            add_impulse(i, reaction, cross(arm, reaction));
        }
        v = next;
    }
    return v;
}

// Moves a particle out of every body it overlaps.
fn bodies_project(pos: vec3<f32>, r: f32) -> vec3<f32> {
    var c = pos;
    let range = broad_range(pos);
    for (var k = range.x; k < range.y; k++) {
        let b = bodies[body_broad[k]];
        let to_body = pos - b.position;
        if dot(to_body, to_body) >= (b.bound + r) * (b.bound + r) {
            continue;
        }
        let nd = body_distance(b, c);
        if nd.w < r {
            c += (r - nd.w) * nd.xyz;
        }
    }
    return c;
}
