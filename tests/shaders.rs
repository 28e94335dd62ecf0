//! Every WGSL module parses and validates with naga, and its structs match the Rust layouts.

use std::mem::{offset_of, size_of};

use bevy_avalanche::compute::scan::{self, ScanUniform};
use bevy_avalanche::sim::gpu::kernels::MODULES;
use bevy_avalanche::sim::layout::{Particle, SimUniform};

/// Every compute module of the crate: `(label, parts, entry points)`.
fn all_modules() -> Vec<(&'static str, &'static [&'static str], &'static [&'static str])> {
    let mut all = MODULES.to_vec();
    all.push(scan::MODULE);
    all.extend(bevy_avalanche::mesher::gpu::MODULES);
    all.extend(bevy_avalanche::render::MODULES);
    all
}

fn parse(parts: &[&str]) -> naga::Module {
    let source = bevy_avalanche::compute::wgsl_source(parts);
    naga::front::wgsl::parse_str(&source).unwrap_or_else(|e| panic!("{}", e.emit_to_string(&source)))
}

#[test]
fn every_module_validates() {
    for (label, parts, entries) in all_modules() {
        let module = parse(parts);
        naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty())
            .validate(&module)
            .unwrap_or_else(|e| panic!("{label}: {e:?}"));
        for entry in entries {
            assert!(module.entry_points.iter().any(|e| e.name == *entry), "{label} lacks {entry}");
        }
    }
}

/// The workgroup storage checked against the device's limit (naga's layout of each module's
/// `var<workgroup>` globals): the scan's exactly, which every device needs, and the staging
/// step's exactly, the most any kernel declares, which `Kernels` checks before it stages.
#[test]
fn workgroup_storage_is_the_most_any_kernel_declares() {
    use bevy_avalanche::sim::gpu::kernels::STAGING_WORKGROUP_BYTES;
    let mut most = 0;
    for (label, parts, _) in all_modules() {
        let module = parse(parts);
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).unwrap();
        let bytes: u32 = module.global_variables.iter().filter(|(_, g)| g.space == naga::AddressSpace::WorkGroup).map(|(_, g)| layouter[g.ty].size).sum();
        if label == scan::MODULE.0 {
            assert_eq!(bytes, scan::WORKGROUP_STORAGE_BYTES);
        }
        if label == "avalanche step" {
            assert_eq!(bytes, STAGING_WORKGROUP_BYTES);
        }
        most = most.max(bytes);
    }
    assert_eq!(most, STAGING_WORKGROUP_BYTES);
}

/// (member name, byte offset) pairs and the size of a WGSL struct.
fn wgsl_layout(module: &naga::Module, name: &str) -> (Vec<(String, u32)>, u32) {
    let (_, ty) = module.types.iter().find(|(_, t)| t.name.as_deref() == Some(name)).unwrap_or_else(|| panic!("no struct {name}"));
    let naga::TypeInner::Struct { members, span } = &ty.inner else { panic!("{name} is not a struct") };
    (members.iter().map(|m| (m.name.clone().unwrap(), m.offset)).collect(), *span)
}

macro_rules! rust_layout {
    ($ty:ty; $($field:ident),* $(,)?) => {
        (vec![$((stringify!($field).to_string(), offset_of!($ty, $field) as u32)),*], size_of::<$ty>() as u32)
    };
}

#[test]
fn layouts_match_wgsl() {
    let step = parse(MODULES[2].1);
    assert_eq!(wgsl_layout(&step, "Particle"), rust_layout!(Particle; pos_radius, vel_inv_mass));
    assert_eq!(
        wgsl_layout(&step, "SimUniform"),
        rust_layout!(SimUniform; spring, damping, shear, attraction, gravity, dt, grid_dims, num_cells,
            terrain_origin, terrain_cell, cell_size, terrain_dims, friction_law, num_particles,
            restitution, friction, coulomb_mu, voellmy_xi, terrain_attraction, attraction_range, contact_model,
            damping_ratio, particle_friction, tangential_ratio, flow_density, rolling_friction, bake_speed, bake_time, deposit_laid, resistance_laid,
            earth_pressure, _pad0, _pad1, _pad2)
    );
    use bevy_avalanche::sim::layout::{ContactSlot, ParticleHistory};
    assert_eq!(wgsl_layout(&step, "ContactSlot"), rust_layout!(ContactSlot; partner, xi));
    assert_eq!(wgsl_layout(&step, "ParticleHistory"), rust_layout!(ParticleHistory; spin, rest, contacts));
    use bevy_avalanche::sim::bodies::layout::{CouplingUniform, GpuBody};
    assert_eq!(
        wgsl_layout(&step, "Body"),
        rust_layout!(GpuBody; position, shape, rotation, linvel, bound, angvel, radius, half_height, first_plane,
            num_planes, flags, friction, restitution, _pad)
    );
    assert_eq!(wgsl_layout(&step, "CouplingUniform"), rust_layout!(CouplingUniform; broad_origin, broad_cell, num_bodies, broad_dims, impulse_quantum, _pad));
    use bevy_avalanche::sim::layout::Blast;
    assert_eq!(wgsl_layout(&parse(MODULES[3].1), "Blast"), rust_layout!(Blast; center_radius, impulse, _pad));
    let scan = parse(scan::MODULE.1);
    assert_eq!(wgsl_layout(&scan, "ScanUniform"), rust_layout!(ScanUniform; len, offsets, _pad1, _pad2));
    use bevy_avalanche::mesher::{cpu::SurfaceVertex, field::MesherUniform, gpu::MODULES as MESHER};
    let generate = parse(MESHER[4].1);
    assert_eq!(
        wgsl_layout(&generate, "MesherUniform"),
        rust_layout!(MesherUniform; fixed_origin, voxel_size, dims, follow, iso, mass_scale, radius_ref, max_triangles)
    );
    assert_eq!(wgsl_layout(&generate, "SurfaceVertex"), rust_layout!(SurfaceVertex; position, normal));
    use bevy_avalanche::render::{MODULES as RENDER, glitter::GlitterUniform, view::SnowView};
    let sprites = parse(RENDER[0].1);
    assert_eq!(
        wgsl_layout(&sprites, "SnowView"),
        rust_layout!(SnowView; clip_from_world, view_from_world, clip_from_view, world_from_view, camera_position,
            exposure, light_direction, sprite_scale, light_color, sprite_lift, ambient, fog_mode, sprite_color,
            surface_color, fog_color, fog_light_color, fog_be, fog_light_exponent, fog_bi, sparkle_size,
            tonemap_in_shader, sprite_colors, sprite_color_scale, sim_second)
    );
    assert_eq!(wgsl_layout(&sprites, "Particle"), rust_layout!(Particle; pos_radius, vel_inv_mass));
    assert_eq!(
        wgsl_layout(&parse(RENDER[2].1), "Glitter"),
        rust_layout!(GlitterUniform; world_from_clip, camera_position, intensity, light_direction, density, light_color, sharpness, viewport, roughness, _pad)
    );
}

/// The shared constants are declared once, in Rust: no WGSL file declares one itself (each
/// module gets them from `compute::constants::SHARED_WGSL`).
#[test]
fn shared_constants_have_no_wgsl_twins() {
    use bevy_avalanche::compute::constants::SHARED_NAMES;
    let mut parts: Vec<&str> = all_modules().iter().flat_map(|(_, parts, _)| parts.iter().copied()).collect();
    parts.push(bevy_avalanche::render::glitter::GLITTER_WGSL);
    for part in parts {
        for name in SHARED_NAMES {
            assert!(!part.contains(&format!("const {name}:")), "a WGSL part declares {name} itself");
        }
    }
}

#[test]
fn rust_constants_match_wgsl() {
    use bevy_avalanche::compute::WORKGROUP_SIZE;
    use bevy_avalanche::compute::scan::SCAN_BLOCK;
    let consts = |parts: &[&str]| {
        let m = parse(parts);
        m.constants
            .iter()
            .filter_map(|(_, c)| {
                let name = c.name.clone()?;
                match m.global_expressions[c.init] {
                    naga::Expression::Literal(naga::Literal::U32(v)) => Some((name, v)),
                    naga::Expression::Literal(naga::Literal::F32(v)) => Some((name, v.to_bits())),
                    _ => None,
                }
            })
            .collect::<std::collections::HashMap<_, _>>()
    };
    assert_eq!(consts(MODULES[1].1)["WORKGROUP_SIZE"], WORKGROUP_SIZE);
    assert_eq!(consts(scan::MODULE.1)["SCAN_BLOCK"], SCAN_BLOCK);
    let step = consts(MODULES[2].1);
    assert_eq!(step["CONTACT_SKIN"], bevy_avalanche::sim::response::CONTACT_SKIN.to_bits());
    assert_eq!(step["DEPTH_QUANTUM"], bevy_avalanche::sim::layout::DEPTH_QUANTUM.to_bits());
    use bevy_avalanche::sim::layout::{CONTACT_GRANULAR, CONTACT_PAPER, CONTACT_SLOTS};
    assert_eq!([step["CONTACT_PAPER"], step["CONTACT_GRANULAR"], step["CONTACT_SLOTS"]], [CONTACT_PAPER, CONTACT_GRANULAR, CONTACT_SLOTS as u32]);
    use bevy_avalanche::sim::layout::{FRICTION_COULOMB, FRICTION_SAMOSAT, FRICTION_VISCOUS, FRICTION_VOELLMY};
    assert_eq!(
        [step["FRICTION_VISCOUS"], step["FRICTION_COULOMB"], step["FRICTION_VOELLMY"], step["FRICTION_SAMOSAT"]],
        [FRICTION_VISCOUS, FRICTION_COULOMB, FRICTION_VOELLMY, FRICTION_SAMOSAT]
    );
    use bevy_avalanche::sim::layout as l;
    assert_eq!(
        [step["SAMOSAT_RS0"], step["SAMOSAT_KAPPA"], step["SAMOSAT_R"], step["SAMOSAT_B"]],
        [l::SAMOSAT_RS0.to_bits(), l::SAMOSAT_KAPPA.to_bits(), l::SAMOSAT_R.to_bits(), l::SAMOSAT_B.to_bits()]
    );
    use bevy_avalanche::sim::bodies::layout as c;
    assert_eq!(
        [step["SHAPE_SPHERE"], step["SHAPE_CAPSULE"], step["SHAPE_CONVEX"], step["BODY_DYNAMIC"]],
        [c::SHAPE_SPHERE, c::SHAPE_CAPSULE, c::SHAPE_CONVEX, c::BODY_DYNAMIC]
    );
    assert_eq!(step["MAX_CONTACT_QUANTA"], c::MAX_CONTACT_QUANTA.to_bits());
    use bevy_avalanche::mesher::gpu as m;
    let surface = consts(m::MODULES[4].1);
    assert_eq!(
        [surface["STATE_DISPATCH"], surface["STATE_DRAW"], surface["STATE_TRIANGLES"], surface["STATE_ACTIVE"], surface["STATE_ORIGIN"]],
        [m::STATE_DISPATCH as u32, m::STATE_DRAW as u32, m::STATE_TRIANGLES as u32, m::STATE_ACTIVE as u32, m::STATE_ORIGIN as u32]
    );
    assert_eq!(surface["CASE_EDGES"], 257, "the case table's offsets come first");
    use bevy_avalanche::render::view as v;
    let snow = consts(bevy_avalanche::render::MODULES[0].1);
    assert_eq!(
        [snow["FOG_OFF"], snow["FOG_LINEAR"], snow["FOG_EXPONENTIAL"], snow["FOG_EXPONENTIAL_SQUARED"], snow["FOG_ATMOSPHERIC"]],
        [v::FOG_OFF, v::FOG_LINEAR, v::FOG_EXPONENTIAL, v::FOG_EXPONENTIAL_SQUARED, v::FOG_ATMOSPHERIC]
    );
}

/// The traffic model counts every storage buffer each pass's kernels touch, and only those:
/// its lists equal the buffers naga finds each entry point reading or writing.
#[test]
fn the_traffic_model_lists_every_buffer_the_kernels_touch() {
    use bevy_avalanche::sim::gpu::traffic::PASSES;
    use std::collections::BTreeSet;
    for pass in &PASSES {
        let mut touched = BTreeSet::new();
        for entry in pass.entry_points {
            let modules = all_modules();
            let (_, parts, _) = modules.iter().find(|(_, _, entries)| entries.contains(entry)).unwrap_or_else(|| panic!("a module with {entry}"));
            let module = parse(parts);
            let info = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty()).validate(&module).unwrap();
            let index = module.entry_points.iter().position(|e| e.name == *entry).unwrap();
            let uses = info.get_entry_point(index);
            for (handle, var) in module.global_variables.iter() {
                if matches!(var.space, naga::AddressSpace::Storage { .. }) && !uses[handle].is_empty() {
                    touched.insert(var.name.clone().unwrap());
                }
            }
        }
        let listed: BTreeSet<String> = pass.accesses.iter().map(|a| a.buffer.to_string()).collect();
        assert_eq!(listed, touched, "pass {}", pass.name);
    }
}
