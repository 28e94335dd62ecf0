#define_import_path bevy_avalanche::particle

// One particle of `GpuSimState::particle_buffer()` (an `array<Particle>` of `slots()` entries, in
// grid order); the twin of `Particle` in layout.rs (checked by a test). Import it in your own
// shaders with `#import bevy_avalanche::particle::Particle`.
struct Particle {
    // Centre (m) and radius (m; 0 once removed).
    pos_radius: vec4<f32>,
    // Velocity (m/s) and inverse mass (1/kg).
    vel_inv_mass: vec4<f32>,
}
