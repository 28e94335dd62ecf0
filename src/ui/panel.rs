//! Drawing the panel: an exclusive system so the inspector can edit resources in place.

use bevy::diagnostic::{DiagnosticPath, DiagnosticsStore, FrameTimeDiagnosticsPlugin};
use bevy::prelude::*;
use bevy_egui::{EguiContext, PrimaryEguiContext, egui};
use bevy_inspector_egui::bevy_inspector::ui_for_resource;

use super::{AvalancheUi, StepRate};
use crate::clock::AvalancheSim;
use crate::coupling::SnowCoupling;
use crate::mesher::MesherSettings;
use crate::params::{DemParams, ParamsRejected, SimSettings, SnowPreset, TerrainContact};
use crate::presets::{LoadPreset, PresetFailed, SavePreset};
use crate::sim::ResetAvalanche;
use crate::sim::spawn::ReleaseZone;
use crate::sim::stats::{SimReadback, SimStats};

/// Shows rejected coefficients and failed presets in the panel.
pub fn collect_messages(mut ui: ResMut<AvalancheUi>, mut rejected: MessageReader<ParamsRejected>, mut failed: MessageReader<PresetFailed>) {
    for ParamsRejected(e) in rejected.read() {
        ui.message = Some(format!("rejected: {e}"));
    }
    for PresetFailed(e) in failed.read() {
        ui.message = Some(format!("{e}"));
    }
}

/// What the buttons asked for, applied after the panel is drawn.
#[derive(Default)]
struct Actions {
    release: bool,
    reset: bool,
    pause: bool,
    step: bool,
    preset: Option<SnowPreset>,
    load: bool,
    save: bool,
}

pub fn draw(world: &mut World) {
    if !world.resource::<AvalancheUi>().visible {
        return;
    }
    let Ok(ctx) = world.query_filtered::<&mut EguiContext, With<PrimaryEguiContext>>().single(world) else { return };
    let mut ctx = ctx.clone();
    let mut actions = Actions::default();
    egui::Window::new("Avalanche").default_width(340.0).show(ctx.get_mut(), |ui| {
        egui::ScrollArea::vertical().show(ui, |ui| {
            controls(world, ui, &mut actions);
            statistics(world, ui);
            presets(world, ui, &mut actions);
            ui.collapsing("Particle contacts (DemParams)", |ui| {
                ui_for_resource::<DemParams>(world, ui);
            });
            ui.collapsing("Terrain contact", |ui| {
                ui_for_resource::<TerrainContact>(world, ui);
            });
            ui.collapsing("Integration", |ui| {
                ui_for_resource::<SimSettings>(world, ui);
            });
            if world.contains_resource::<SnowCoupling>() {
                ui.collapsing("Coupling with rigid bodies", |ui| {
                    ui_for_resource::<SnowCoupling>(world, ui);
                });
            }
            if world.contains_resource::<MesherSettings>() {
                ui.collapsing("Snow surface (marching cubes)", |ui| {
                    ui_for_resource::<MesherSettings>(world, ui);
                });
            }
            #[cfg(feature = "debug")]
            if world.contains_resource::<crate::debug::AvalancheDebug>() {
                ui.collapsing("Debug drawing", |ui| {
                    ui_for_resource::<crate::debug::AvalancheDebug>(world, ui);
                });
            }
        });
    });
    apply(world, actions);
}

fn controls(world: &mut World, ui: &mut egui::Ui, actions: &mut Actions) {
    let paused = world.resource::<Time<AvalancheSim>>().context().paused;
    ui.horizontal(|ui| {
        actions.release = ui.button("Release").on_hover_text("release the first zone again").clicked();
        actions.reset = ui.button("Reset").clicked();
        actions.pause = ui.button(if paused { "Resume" } else { "Pause" }).clicked();
        actions.step = ui.button("Step").on_hover_text("one frame of substeps").clicked();
    });
}

fn statistics(world: &mut World, ui: &mut egui::Ui) {
    let stats = world.resource::<SimStats>().clone();
    let rate = world.resource::<StepRate>().substeps_per_second;
    let readback = world.resource::<SimReadback>().enabled;
    #[cfg(feature = "rapier")]
    let ice = world.get_resource::<crate::ice::IceStats>().copied();
    let diagnostics = world.get_resource::<DiagnosticsStore>();
    let avg = |path: String| diagnostics?.get(&DiagnosticPath::new(path)).and_then(|d| d.smoothed());
    let frame = avg(FrameTimeDiagnosticsPlugin::FRAME_TIME.as_str().to_string());
    let passes: Vec<(&str, Option<f64>)> =
        ["simulation", "mesher", "surface", "sprites", "glitter"].into_iter().map(|p| (p, avg(format!("render/avalanche_{p}/elapsed_gpu")))).collect();
    ui.separator();
    egui::Grid::new("avalanche stats").num_columns(2).show(ui, |ui| {
        let mut row = |k: &str, v: String| {
            ui.label(k);
            ui.label(v);
            ui.end_row();
        };
        row("backend", format!("{:?}", stats.backend));
        row("particles", format!("{} live / {} slots", stats.live, stats.slots));
        row("removed", format!("{} off terrain, {} non-finite", stats.removed_outside, stats.removed_non_finite));
        row("substeps/s", format!("{rate:.0}"));
        row("sim time", format!("{:.2} s", stats.sim_time));
        let ke = if readback || stats.backend.is_cpu() { format!("{:.3e} J", stats.kinetic_energy) } else { "off (SimReadback disabled)".into() };
        row("kinetic energy", ke);
        row("frame", frame.map_or("n/a".into(), |v| format!("{v:.2} ms")));
        #[cfg(feature = "rapier")]
        if let Some(ice) = ice {
            row("ice slates", format!("{} slates, {} joints intact, {} broken", ice.slates, ice.joints_intact, ice.joints_broken));
        }
        for (pass, ms) in passes {
            row(&format!("  {pass}"), ms.map_or("n/a (no timestamp queries)".into(), |v| format!("{v:.3} ms GPU")));
        }
    });
}

fn presets(world: &mut World, ui: &mut egui::Ui, actions: &mut Actions) {
    ui.separator();
    ui.horizontal(|ui| {
        ui.label("Preset:");
        if ui.button("dry / icy").clicked() {
            actions.preset = Some(SnowPreset::DRY_ICY);
        }
        if ui.button("wet / slushy").clicked() {
            actions.preset = Some(SnowPreset::WET_SLUSHY);
        }
        if ui.button("paper").clicked() {
            actions.preset = Some(SnowPreset::PAPER);
        }
    });
    let mut state = world.resource_mut::<AvalancheUi>();
    ui.horizontal(|ui| {
        ui.text_edit_singleline(&mut state.preset_name);
        actions.load = ui.button("Load").clicked();
        actions.save = ui.button("Save").clicked();
    });
    if let Some(message) = &state.message {
        ui.colored_label(egui::Color32::from_rgb(230, 160, 60), message);
    }
}

fn apply(world: &mut World, actions: Actions) {
    if actions.release {
        let zone = world.query::<&ReleaseZone>().iter(world).next().cloned();
        if let Some(zone) = zone {
            world.spawn(zone);
        }
    }
    if actions.reset {
        world.write_message(ResetAvalanche);
    }
    {
        let mut clock = world.resource_mut::<Time<AvalancheSim>>();
        let sim = clock.context_mut();
        if actions.pause {
            sim.paused = !sim.paused;
        }
        if actions.step {
            sim.single_step();
        }
    }
    if let Some(preset) = actions.preset {
        *world.resource_mut::<DemParams>() = preset.dem;
        *world.resource_mut::<TerrainContact>() = preset.terrain;
    }
    let state = world.resource::<AvalancheUi>();
    let path = state.preset_dir.join(format!("{}.ron", state.preset_name.trim()));
    if actions.load {
        world.write_message(LoadPreset(path.clone()));
    }
    if actions.save {
        world.write_message(SavePreset(path.clone()));
        world.resource_mut::<AvalancheUi>().message = Some(format!("saved {}", path.display()));
    }
}
