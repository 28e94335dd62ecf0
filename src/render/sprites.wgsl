#import bevy_avalanche::particle::Particle
#import bevy_avalanche::snow::{view, shade_snow, finish_color, snow_mask, apply_fog}

// Particles as lit sphere impostors, pulled straight from the simulation's buffer: six vertices
// per particle make a camera-facing quad; the fragment shader carves the sphere, writes its true
// depth and shades it. Removed particles collapse to nothing.

@group(0) @binding(1) var<storage, read> particles: array<Particle>;

struct SpriteOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) uv: vec2<f32>,
    @location(1) centre_view: vec3<f32>,
    @location(2) radius: f32,
    @location(3) speed: f32,
}

// The colour of the fastest sprites when `speed_colors` is on (linear).
const FAST = vec3<f32>(1.0, 0.25, 0.03);

const CORNERS = array<vec2<f32>, 6>(
    vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, -1.0), vec2<f32>(1.0, 1.0),
    vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, 1.0), vec2<f32>(-1.0, 1.0),
);

@vertex
fn vertex(@builtin(vertex_index) vertex: u32, @builtin(instance_index) instance: u32) -> SpriteOut {
    var out: SpriteOut;
    let p = particles[instance];
    let r = p.pos_radius.w * view.sprite_scale;
    if !(p.pos_radius.w > 0.0) {
        out.clip = vec4<f32>(0.0, 0.0, -1.0, 1.0);
        return out;
    }
    // Lift the sphere towards the camera so it stands slightly proud of the surface.
    var centre = (view.view_from_world * vec4<f32>(p.pos_radius.xyz, 1.0)).xyz;
    centre += normalize(-centre) * view.sprite_lift;
    let corner = CORNERS[vertex];
    out.clip = view.clip_from_view * vec4<f32>(centre + vec3<f32>(corner * r, 0.0), 1.0);
    out.uv = corner;
    out.centre_view = centre;
    out.radius = r;
    out.speed = length(p.vel_inv_mass.xyz);
    return out;
}

struct SpriteFragment {
    @location(0) color: vec4<f32>,
    @location(1) snow: vec4<f32>,
    @builtin(frag_depth) depth: f32,
}

@fragment
fn fragment(in: SpriteOut) -> SpriteFragment {
    let d2 = dot(in.uv, in.uv);
    if d2 > 1.0 {
        discard;
    }
    let n_view = vec3<f32>(in.uv, sqrt(1.0 - d2));
    let p_view = in.centre_view + n_view * in.radius;
    let clip = view.clip_from_view * vec4<f32>(p_view, 1.0);
    let n = normalize((view.world_from_view * vec4<f32>(n_view, 0.0)).xyz);
    let p = (view.world_from_view * vec4<f32>(p_view, 1.0)).xyz;
    var out: SpriteFragment;
    var base = view.sprite_color.rgb;
    if view.speed_colors > 0.0 {
        base = mix(base, FAST, clamp(in.speed / view.speed_colors, 0.0, 1.0));
    }
    out.color = finish_color(apply_fog(shade_snow(base, n, p), p));
    out.snow = snow_mask(n, p);
    out.depth = clip.z / clip.w;
    return out;
}
