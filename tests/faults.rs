//! GPU faults: kernels the device refuses, limits the simulation exceeds, adapters without
//! compute or optional features, and a render device lost mid-run. Each ends in an error naming
//! the cause or in the CPU path simulating on, never in a panic.

use std::sync::atomic::{AtomicUsize, Ordering};

use avalanche_examples::headless::{finish_for_manual_updates, headless_plugins};
use bevy::prelude::*;
use bevy::render::error_handler::{RenderError, RenderErrorHandler, RenderErrorPolicy};
use bevy::render::renderer::RenderDevice;
use bevy::render::settings::{RenderCreation, WgpuSettings};
use bevy::render::{RenderApp, RenderPlugin};
use bevy_avalanche::compute::{PipelinesCreated, compile, headless_device, headless_device_with};
use bevy_avalanche::params::{ActiveParams, ContactModel};
use bevy_avalanche::prelude::*;
use bevy_avalanche::sim::fault::{GpuFallback, GpuFault, GpuFaulted, GpuResumed};
use bevy_avalanche::sim::gpu::kernels::Kernels;
use bevy_avalanche::sim::gpu::{GpuSim, GpuSimError};
use bevy_avalanche::sim::headless::HeadlessSim;
use bevy_avalanche::sim::layout::{CONTACT_GRANULAR, SimUniform};

use crate::common::{Rng, block, cpu_steps, flat, gpu, grid, uniform};

/// A device of the test adapter with no optional features and the adapter's limits changed by
/// `limit`.
fn device_with(limit: impl FnOnce(&mut wgpu::Limits)) -> (wgpu::Device, wgpu::Queue) {
    let (device, queue, _) = headless_device_with(limit).expect("a Vulkan adapter (lavapipe) and a device with lowered limits");
    (device, queue)
}

#[test]
fn a_kernel_the_device_refuses_is_an_error_naming_it() {
    let g = gpu();
    let err = compile(&g.device, "broken module", &["@compute @workgroup_size(1) fn main( {"], &["main"], Default::default()).expect_err("a WGSL syntax error");
    assert_eq!(err.label, "broken module");
    assert!(!err.message.is_empty());
    let err =
        compile(&g.device, "no such entry", &["@compute @workgroup_size(1) fn main() {}"], &["absent"], Default::default()).expect_err("a missing entry point");
    assert_eq!(err.label, "no such entry");
    // The device goes on working.
    assert!(compile(&g.device, "fine", &["@compute @workgroup_size(1) fn main() {}"], &["main"], Default::default()).is_ok());
}

#[test]
fn too_little_workgroup_storage_refuses_the_kernels() {
    // The prefix scan keeps 9 KiB in workgroup storage; WebGPU guarantees 16 KiB.
    let (device, _) = device_with(|l| l.max_compute_workgroup_storage_size = 4096);
    let err = Kernels::new(&device).err().expect("the scan needs more than 4 KiB of workgroup storage");
    assert_eq!(err.label, "avalanche scan", "{err}");
    let err = GpuSim::new(&device, grid(UVec3::splat(8)), 64).err().expect("no simulation without its kernels");
    assert!(matches!(err, GpuSimError::Kernels(_)), "{err}");
    // The staging step keeps its staged candidates and their bookkeeping within WebGPU's 16 KiB,
    // and needs nearly all of them: below, staging is refused, and the kernels an adapter gets
    // by default do not stage.
    use bevy_avalanche::sim::gpu::kernels::STAGING_WORKGROUP_BYTES;
    assert!((15 * 1024..=16 * 1024).contains(&STAGING_WORKGROUP_BYTES));
    let (device, _) = device_with(|l| l.max_compute_workgroup_storage_size = 16 * 1024);
    assert!(Kernels::with_staging(&device, true).is_ok_and(|k| k.stages));
    let (device, _) = device_with(|l| l.max_compute_workgroup_storage_size = 15 * 1024);
    let err = Kernels::with_staging(&device, true).err().expect("the staging step needs more than 15 KiB");
    assert_eq!(err.label, "avalanche step", "{err}");
    assert!(!Kernels::stages_on(&device));
    assert!(Kernels::new(&device).is_ok_and(|k| !k.stages));
}

#[test]
fn too_few_storage_buffers_per_stage_is_refused() {
    // WebGPU's default of 8 storage buffers per stage is below the step's 18.
    let (device, _) = device_with(|l| l.max_storage_buffers_per_shader_stage = 8);
    let err = GpuSim::new(&device, grid(UVec3::splat(8)), 64).err().expect("the step binds 18");
    assert_eq!(err, GpuSimError::TooFewStorageBuffers { needed: 18, max: 8 });
}

/// Without any optional feature (no timestamp queries, no subgroups) the GPU path steps as the
/// CPU oracle does.
#[test]
fn without_optional_features_the_gpu_path_matches_the_oracle() {
    let (device, queue) = device_with(|_| {});
    assert_eq!(device.features(), wgpu::Features::empty());
    let (planes, g) = (flat(32), grid(UVec3::splat(16)));
    let active = ActiveParams::default();
    let particles = block(Vec3::new(10.0, 0.6, 10.0), 6, 4, 6, &mut Rng(7));
    let u = uniform(&active, &g, &planes, particles.len() as u32);
    let mut sim = HeadlessSim::gpu_on(device, queue, g, particles.len() as u32, &planes, u).expect("a GPU simulation");
    sim.add(&particles);
    sim.step(40);
    let cpu = cpu_steps(g, &planes, &u, &particles, 40);
    let got = sim.particles().expect("read back");
    let worst = got.iter().zip(&cpu.particles).map(|(a, b)| a.position().distance(b.position())).fold(0.0, f32::max);
    assert!(worst < 1e-4, "largest position difference {worst} m");
}

/// The largest capacity a device holds fits and runs; one slot more is refused naming the buffer.
/// The granular law's history is checked when that law is first used.
#[test]
fn capacity_at_the_binding_limit_fits_and_one_past_is_refused() {
    let (device, queue) = device_with(|l| l.max_storage_buffer_binding_size = 1 << 20);
    let g = grid(UVec3::new(16, 8, 16));
    let limits = device.limits();
    let max = GpuSim::max_capacity(&limits, &g, false);
    assert_eq!(max, (1 << 20) / std::mem::size_of::<bevy_avalanche::sim::layout::Particle>() as u32, "the particle array binds first");
    let planes = flat(32);
    let mut u = uniform(&ActiveParams::default(), &g, &planes, 0);
    u.contact_model = 0;
    let mut at = HeadlessSim::gpu_on(device.clone(), queue.clone(), g, max, &planes, u).expect("the largest capacity fits");
    let particles = block(Vec3::new(10.0, 0.6, 10.0), 4, 2, 4, &mut Rng(3));
    at.add(&particles);
    at.step(5);
    assert_eq!(at.particles().expect("read back").len(), particles.len());
    let err = GpuSim::new(&device, g, max + 1).err().expect("one slot past the limit");
    assert!(matches!(err, GpuSimError::BufferTooLarge { what: "the particle array", max: 1048576, .. }), "{err}");

    let granular = GpuSim::max_capacity(&limits, &g, true);
    assert!(granular < max, "the history is the larger buffer: {granular} vs {max}");
    let mut granular_u = u;
    granular_u.contact_model = CONTACT_GRANULAR;
    let mut sim = GpuSim::new(&device, g, granular).expect("fits");
    sim.write_uniform(&device, &queue, &granular_u, 1).expect("the history fits");
    let mut sim = GpuSim::new(&device, g, granular + 1).expect("fits for the paper's law");
    sim.write_uniform(&device, &queue, &u, 1).expect("the paper's law needs no history");
    let err = sim.write_uniform(&device, &queue, &granular_u, 1).expect_err("the history is one slot too large");
    assert!(matches!(err, GpuSimError::BufferTooLarge { what: "a page of the granular history", .. }), "{err}");
}

/// A granular history larger than a binding lies in two pages, which the step compiled for pages
/// reads: a pile stepped on a device whose bindings hold half its history (most slots past the
/// first page touching) holds every bit of the particles and history that it holds on a device
/// that binds the history whole. Then, with the slower half of the particles at rest by the rest
/// clocks' measure, the bake pass reads each slot's clock from its page: it bakes the same of them
/// into the same deposit on both devices.
#[test]
fn a_history_in_two_pages_steps_and_bakes_as_one_binding_does() {
    const SLOTS: u32 = 1000;
    let g = grid(UVec3::splat(16));
    let planes = flat(32);
    let mut u = uniform(&ActiveParams::default(), &g, &planes, 0);
    u.contact_model = CONTACT_GRANULAR;
    let pile = block(Vec3::new(3.0, 0.51, 3.0), 10, 8, 10, &mut Rng(7));
    let run = |limit: fn(&mut wgpu::Limits)| {
        let (device, queue) = device_with(limit);
        let mut sim = HeadlessSim::gpu_on(device, queue, g, SLOTS, &planes, u).expect("the history fits");
        sim.add(&pile);
        sim.step(40);
        let stepped = sim.state().expect("read back");
        let mut speeds: Vec<f32> = stepped.particles.iter().map(|p| p.velocity().length()).collect();
        speeds.sort_by(f32::total_cmp);
        sim.set_uniform(SimUniform { bake_speed: speeds[speeds.len() / 2], bake_time: u.dt, ..u }).expect("the same law");
        sim.step(1);
        sim.bake();
        sim.step(1);
        (stepped, sim.state().expect("read back"), sim.deposit().expect("read back"))
    };
    let paged = run(|l| l.max_storage_buffer_binding_size = SLOTS as u64 / 2 * 128);
    let whole = run(|_| {});
    let touching = whole.0.history[SLOTS as usize / 2..pile.len()].iter().filter(|h| h.contacts[0].partner != 0).count();
    assert!(touching > 200, "{touching} slots past the first page remember a contact");
    assert!(bits(&paged.0) == bits(&whole.0), "the particles or history differ");
    let baked = whole.1.particles.iter().filter(|p| !p.is_alive()).count();
    assert!(baked > pile.len() / 4 && baked < pile.len() * 3 / 4, "{baked} of {} baked", pile.len());
    assert!(bits(&paged.1) == bits(&whole.1), "the baked particles or history differ");
    assert!(paged.2 == whole.2 && paged.2.iter().any(|&c| c > 0), "the deposits differ or are empty");
}

/// A state read back from a history in two pages and restored into another simulation of the
/// same device's pages steps on as the first does, bit for bit: the reads and writes join and split
/// the pages where the steps do.
#[test]
fn a_state_restored_into_two_pages_steps_on_as_it_was() {
    const SLOTS: u32 = 1000;
    let (device, queue) = device_with(|l| l.max_storage_buffer_binding_size = SLOTS as u64 / 2 * 128);
    let (g, planes) = (grid(UVec3::splat(16)), flat(32));
    let mut u = uniform(&ActiveParams::default(), &g, &planes, 0);
    u.contact_model = CONTACT_GRANULAR;
    let mut first = HeadlessSim::gpu_on(device.clone(), queue.clone(), g, SLOTS, &planes, u).expect("the history fits");
    first.add(&block(Vec3::new(3.0, 0.51, 3.0), 10, 8, 10, &mut Rng(7)));
    first.step(30);
    let state = first.state().expect("read back");
    assert!(state.history[SLOTS as usize / 2..].iter().filter(|h| h.contacts[0].partner != 0).count() > 200, "the second page holds contacts");
    let mut second = HeadlessSim::gpu_on(device, queue, g, SLOTS, &planes, u).expect("the history fits");
    second.restore(&state).expect("the same simulation");
    first.step(10);
    second.step(10);
    assert!(bits(&first.state().expect("read back")) == bits(&second.state().expect("read back")));
}

/// Every bit of a state's particles and history.
fn bits(s: &bevy_avalanche::sim::headless::SimState) -> (Vec<u32>, Vec<u32>) {
    (bytemuck::cast_slice::<_, u32>(&s.particles).to_vec(), bytemuck::cast_slice::<_, u32>(&s.history).to_vec())
}

/// The benchmark meets a size past the device's limits with a row that says why, and goes on:
/// the sizes that fit are timed, and the table names the buffer that did not fit.
#[test]
fn the_benchmark_refuses_a_size_past_the_limits_in_its_row() {
    let (device, queue, info) = headless_device_with(|l| l.max_storage_buffer_binding_size = 1 << 20).expect("a device with lowered limits");
    // The granular history is 128 B a slot, in two pages where it overflows a binding: 16,384
    // slots fill two pages of 1 MiB, 32,768 do not (their particles fill one binding exactly).
    let paths = avalanche_run::bench::Paths { gpu: true, cpu: false, gpu_staging: None, cpu_pairs: true, cpu_substeps: None };
    let rows = avalanche_run::bench::run_bench_on(&device, &queue, &info, &[4096, 32_768], 0.05, paths, bevy_avalanche::params::SnowPreset::DRY_ICY)
        .expect("the benchmark runs");
    assert_eq!(rows.len(), 2);
    assert!(rows[0].gpu.as_ref().is_some_and(|t| t.mparticle_steps_per_s > 0.0) && rows[0].gpu_refused.is_none(), "{:?}", rows[0]);
    assert!(rows[1].gpu.is_none(), "{:?}", rows[1]);
    let why = rows[1].gpu_refused.as_deref().expect("the larger size is refused");
    assert!(why.contains("granular history"), "{why}");
    assert_eq!(rows[1].gpu_history_bytes_per_particle, bevy_avalanche::sim::gpu::history_bytes_per_particle() as f64);
    // The largest binding, against the device's: the history in one page at 4,096 slots, and at
    // 32,768 a page of half of them, twice the limit.
    assert_eq!(rows[0].gpu_largest_binding, ("a page of the granular history".to_owned(), 4096 * 128));
    assert_eq!(rows[1].gpu_largest_binding, ("a page of the granular history".to_owned(), 16_384 * 128));
    assert!(rows.iter().all(|r| r.gpu_max_binding == 1 << 20));
    let table = avalanche_run::bench::table(&rows);
    assert!(table.contains("32768: the GPU path refused it") && table.contains("granular history"), "{table}");
    assert!(table.contains("largest GPU binding of the device's 1048576 B: 4096 a page of the granular history 524288 B"), "{table}");
}

/// A lost device fails the GPU reads with an error instead of a panic.
#[test]
fn reads_from_a_lost_device_are_errors() {
    let (device, queue, _) = headless_device().expect("a device of its own");
    let (planes, g) = (flat(16), grid(UVec3::splat(8)));
    let u = uniform(&ActiveParams::default(), &g, &planes, 0);
    let mut sim = HeadlessSim::gpu_on(device.clone(), queue, g, 64, &planes, u).expect("a GPU simulation");
    sim.add(&block(Vec3::new(4.0, 0.6, 4.0), 2, 2, 2, &mut Rng(1)));
    sim.step(2);
    assert!(sim.particles().is_ok());
    device.destroy();
    assert!(sim.particles().is_err(), "a destroyed device cannot be read");
    assert!(sim.counters().is_err());
}

/// The app's render error handler, counting its calls: keeps the app running.
static APP_HANDLER_CALLS: AtomicUsize = AtomicUsize::new(0);

fn keep_running(_: &RenderError, _: &mut World, _: &mut World) -> RenderErrorPolicy {
    APP_HANDLER_CALLS.fetch_add(1, Ordering::Relaxed);
    RenderErrorPolicy::StopRendering
}

/// A GPU app on an incline, with the adapter's limits changed by `limit`, particles read back
/// every frame and the app's own error handler.
fn app_with(limit: impl FnOnce(&mut wgpu::Limits), capacity: u32) -> App {
    let (device, _, _) = headless_device().expect("a Vulkan adapter (lavapipe)");
    let mut limits = device.limits();
    limit(&mut limits);
    let settings = WgpuSettings { constrained_limits: Some(limits), ..default() };
    let render = RenderPlugin { render_creation: RenderCreation::Automatic(Box::new(settings)), synchronous_pipeline_compilation: true, ..default() };
    let mut app = App::new();
    app.insert_resource(RenderErrorHandler(keep_running));
    app.add_plugins((headless_plugins().disable::<bevy::log::LogPlugin>().set(render), AvalanchePlugins));
    let map = Heightmap::inclined(96, 1.0, 35f32.to_radians());
    let handle = app.world_mut().resource_mut::<Assets<Heightmap>>().add(map);
    app.world_mut().spawn(AvalancheTerrain::new(handle));
    app.world_mut().spawn(ReleaseZone::rect(Vec2::new(30.0, 48.0), Vec2::new(6.0, 6.0), 2.0));
    app.insert_resource(SimConfig { capacity, grid_dims: UVec3::new(64, 32, 64), ..default() });
    app.insert_resource(SimReadback { enabled: true, interval: 1 });
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().mode = ClockMode::FixedSubsteps(4);
    finish_for_manual_updates(&mut app);
    app
}

fn fallbacks(app: &mut App) -> Vec<GpuFallback> {
    app.world_mut().resource_mut::<Messages<GpuFallback>>().drain().collect()
}

/// The snow moves on: more substeps and the centroid further downhill after `frames` frames.
fn flows_on(app: &mut App, frames: usize) {
    let before = app.world().resource::<SimStats>().clone();
    for _ in 0..frames {
        app.update();
    }
    let after = app.world().resource::<SimStats>();
    assert!(after.substeps >= before.substeps + 4 * frames as u64, "{} -> {} substeps", before.substeps, after.substeps);
    assert!(after.centroid.x > before.centroid.x + 0.01, "flows downhill: {} -> {}", before.centroid, after.centroid);
    assert_eq!(after.live as u64 + after.removed_outside as u64 + after.removed_non_finite as u64 + after.baked as u64, after.released, "{after:?}");
}

/// The render device is destroyed mid-run: the simulation goes on on the CPU path from the last
/// readback, the fault is reported once, the app's handler still decides for the renderer, and
/// nothing panics.
#[test]
fn a_lost_device_moves_the_simulation_to_the_cpu_from_the_last_readback() {
    let mut app = app_with(|_| {}, 4096);
    let mut live_before = 0;
    for _ in 0..40 {
        app.update();
        live_before = app.world().resource::<ParticleSnapshot>().particles.iter().filter(|p| p.is_alive()).count();
        if live_before > 0 && app.world().resource::<ParticleSnapshot>().substeps >= 40 {
            break;
        }
    }
    assert!(live_before > 250, "{live_before} particles read back");
    assert_eq!(app.world().resource::<SimStats>().backend, SimBackend::Gpu);
    assert!(fallbacks(&mut app).is_empty());
    app.world().resource::<RenderDevice>().wgpu_device().destroy();
    let mut sent = Vec::new();
    for _ in 0..10 {
        app.update();
        sent.extend(fallbacks(&mut app));
    }
    assert_eq!(sent.len(), 1, "reported once: {sent:?}");
    assert!(matches!(sent[0].fault, GpuFault::DeviceLost(_)), "{:?}", sent[0]);
    assert!(sent[0].kept as usize >= live_before, "kept {} of {live_before} read back before the loss", sent[0].kept);
    assert_eq!(app.world().resource::<SimStats>().backend, SimBackend::CpuAfterFault);
    assert!(app.world().get_resource::<GpuFaulted>().is_some());
    // The particles kept their tags: all the live snow is the zone's.
    let zone = app.world().resource::<ZoneStats>().zones[0];
    assert_eq!(zone.live, app.world().resource::<SimStats>().live);
    assert!(APP_HANDLER_CALLS.load(Ordering::Relaxed) > 0, "the app's handler decides for the renderer");
    flows_on(&mut app, 10);
    assert!(fallbacks(&mut app).is_empty(), "no second report");
}

/// An adapter without compute shaders (here: a device limited to no compute workgroups)
/// simulates on the CPU path from the start.
#[test]
fn without_compute_the_app_simulates_on_the_cpu() {
    let mut app = app_with(
        |l| {
            l.max_compute_workgroups_per_dimension = 0;
            l.max_compute_invocations_per_workgroup = 0;
            l.max_compute_workgroup_size_x = 0;
            l.max_compute_workgroup_size_y = 0;
            l.max_compute_workgroup_size_z = 0;
            l.max_compute_workgroup_storage_size = 0;
        },
        4096,
    );
    for _ in 0..5 {
        app.update();
    }
    assert_eq!(app.world().resource::<SimStats>().backend, SimBackend::Cpu);
    assert!(app.world().resource::<SimStats>().live > 250);
    flows_on(&mut app, 5);
}

/// Kernels the device refuses (too little workgroup storage) send the app to the CPU path
/// before any particle is released, so none is lost.
#[test]
fn kernels_the_device_refuses_send_the_app_to_the_cpu() {
    let mut app = app_with(|l| l.max_compute_workgroup_storage_size = 4096, 4096);
    let mut sent = Vec::new();
    for _ in 0..5 {
        app.update();
        sent.extend(fallbacks(&mut app));
    }
    assert_eq!(sent.len(), 1, "{sent:?}");
    assert!(matches!(&sent[0].fault, GpuFault::Kernels(why) if why.contains("avalanche scan")), "{:?}", sent[0]);
    assert_eq!((sent[0].kept, sent[0].lost), (0, 0));
    let stats = app.world().resource::<SimStats>().clone();
    assert_eq!(stats.backend, SimBackend::CpuAfterFault);
    assert!(stats.live > 250 && stats.live as u64 == stats.released, "{stats:?}");
    flows_on(&mut app, 5);
}

/// A capacity one past what the device binds falls back to the CPU path, naming the buffer; the
/// largest that fits stays on the GPU.
#[test]
fn a_capacity_past_the_device_limit_falls_back_to_the_cpu() {
    let binding = 1 << 22;
    let config = SimConfig { capacity: 4096, grid_dims: UVec3::new(64, 32, 64), ..default() };
    let limits = wgpu::Limits { max_storage_buffer_binding_size: binding, max_buffer_size: binding, ..wgpu::Limits::default() };
    let max = GpuSim::max_capacity(&limits, &config.grid(), true);
    let lower = |l: &mut wgpu::Limits| l.max_storage_buffer_binding_size = binding;
    for (capacity, expected) in [(max, SimBackend::Gpu), (max + 1, SimBackend::CpuAfterFault)] {
        let mut app = app_with(lower, capacity);
        app.world_mut().resource_mut::<DemParams>().model = ContactModel::Granular;
        let mut sent = Vec::new();
        for _ in 0..8 {
            app.update();
            sent.extend(fallbacks(&mut app));
        }
        assert_eq!(app.world().resource::<SimStats>().backend, expected, "capacity {capacity} of {max}");
        match expected {
            SimBackend::Gpu => assert!(sent.is_empty(), "{sent:?}"),
            _ => assert!(
                matches!(&sent[..], [GpuFallback { fault: GpuFault::DoesNotFit(why), kept: 0, lost: 0, .. }] if why.contains("granular history")),
                "{sent:?}"
            ),
        }
        flows_on(&mut app, 5);
    }
}

fn recover(error: &RenderError, _: &mut World, _: &mut World) -> RenderErrorPolicy {
    match error.ty {
        bevy::render::error_handler::ErrorType::DeviceLost => RenderErrorPolicy::Recover(RenderCreation::Automatic(Box::default())),
        _ => RenderErrorPolicy::StopRendering,
    }
}

/// The app's handler recreates the renderer after the loss: the new device compiles the kernels
/// again, nothing of the old one is used, and the GPU path takes over again from the CPU path's
/// particles, every one of them.
#[test]
fn after_a_recreated_renderer_the_gpu_path_resumes() {
    let mut app = app_with(|_| {}, 4096);
    app.insert_resource(RenderErrorHandler(recover));
    bevy_avalanche::sim::fault::observe_render_errors(&mut app);
    for _ in 0..20 {
        app.update();
    }
    let compiled = |app: &App| app.sub_app(RenderApp).world().resource::<PipelinesCreated>().get();
    let before = compiled(&app);
    app.world().resource::<RenderDevice>().wgpu_device().destroy();
    let (mut lost, mut resumed) = (Vec::new(), Vec::new());
    for _ in 0..30 {
        app.update();
        lost.extend(fallbacks(&mut app));
        resumed.extend(app.world_mut().resource_mut::<Messages<GpuResumed>>().drain());
        if !resumed.is_empty() {
            break;
        }
    }
    assert_eq!(lost.len(), 1, "{lost:?}");
    assert_eq!(compiled(&app), 2 * before, "the new device's kernels");
    let carried = app.world().resource::<SimStats>().live;
    assert_eq!(resumed, [GpuResumed { particles: carried }]);
    assert_eq!(app.world().resource::<SimStats>().backend, SimBackend::Gpu);
    assert!(app.world().get_resource::<GpuFaulted>().is_none());
    // Every particle carried over is read back from the new device, and they flow on.
    for _ in 0..5 {
        app.update();
    }
    let readback = app.world().resource::<ParticleSnapshot>().particles.iter().filter(|p| p.is_alive()).count() as u32;
    assert_eq!(readback, carried);
    assert_eq!(app.world().resource::<ZoneStats>().zones[0].live, carried, "with their zone's tags");
    flows_on(&mut app, 10);
}
