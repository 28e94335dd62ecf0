//! The in-game parameter panel (feature `ui`): every coefficient resource with its valid range and
//! unit (bevy-inspector-egui), presets, release/reset/pause/step, and live statistics.
//!
//! [`AvalancheUiPlugin`] adds `bevy_egui` (unless present). The panel toggles with
//! [`AvalancheUi::toggle_key`] (F1). Egui draws after the cameras' post-processing, so the glitter
//! pass never sparkles on the panel.

mod panel;

use std::path::PathBuf;

use bevy::diagnostic::FrameTimeDiagnosticsPlugin;
use bevy::prelude::*;
use bevy::render::diagnostic::RenderDiagnosticsPlugin;
use bevy_egui::{EguiPlugin, EguiPrimaryContextPass};
use bevy_inspector_egui::DefaultInspectorConfigPlugin;

use crate::sim::stats::{SimReadback, SimStats};

/// Panel state and settings.
#[derive(Resource, Clone, Debug)]
pub struct AvalancheUi {
    /// Whether the panel shows.
    pub visible: bool,
    /// The key that shows and hides it.
    pub toggle_key: KeyCode,
    /// Folder of the preset files (`<name>.ron`), an asset path (under the asset folder).
    pub preset_dir: PathBuf,
    /// Name typed in the save/load box.
    pub preset_name: String,
    /// The last preset or coefficient message shown.
    pub message: Option<String>,
    /// While the panel shows, read the particles back every this many frames (a non-blocking
    /// copy, for the statistics) if nothing else does; `None`: never turn the readback on.
    pub stats_readback: Option<u32>,
    /// The panel turned [`SimReadback`] on (and turns it off when hidden).
    readback_ours: bool,
}

impl Default for AvalancheUi {
    fn default() -> Self {
        Self {
            visible: true,
            toggle_key: KeyCode::F1,
            preset_dir: PathBuf::from("presets"),
            preset_name: "my_snow".into(),
            message: None,
            stats_readback: Some(15),
            readback_ours: false,
        }
    }
}

/// Substeps per second of wall-clock time, smoothed over about half a second.
#[derive(Resource, Clone, Copy, Debug, Default)]
pub struct StepRate {
    /// Substeps simulated per second of real time, over the last half second or more.
    pub substeps_per_second: f64,
    last: Option<(f64, u64)>,
}

/// The egui panel.
pub struct AvalancheUiPlugin;

impl Plugin for AvalancheUiPlugin {
    fn build(&self, app: &mut App) {
        if !app.is_plugin_added::<EguiPlugin>() {
            app.add_plugins(EguiPlugin::default());
        }
        if !app.is_plugin_added::<DefaultInspectorConfigPlugin>() {
            app.add_plugins(DefaultInspectorConfigPlugin);
        }
        if !app.is_plugin_added::<FrameTimeDiagnosticsPlugin>() {
            app.add_plugins(FrameTimeDiagnosticsPlugin::default());
        }
        // GPU time per pass (timestamp queries, where the adapter has them).
        if !app.is_plugin_added::<RenderDiagnosticsPlugin>() {
            app.add_plugins(RenderDiagnosticsPlugin);
        }
        app.init_resource::<AvalancheUi>()
            .init_resource::<StepRate>()
            .add_systems(Update, (toggle, stats_readback, measure_rate, panel::collect_messages).chain())
            .add_systems(EguiPrimaryContextPass, panel::draw);
        // Egui prepares its paint callbacks with exclusive world access: after the snow's draws
        // and glitter, which it paints over.
        if let Some(render_app) = app.get_sub_app_mut(bevy::render::RenderApp) {
            render_app.configure_sets(bevy::core_pipeline::schedule::Core3d, crate::AvalancheRenderSystems::Draw.before(bevy_egui::render::prepare_egui_pass));
        }
    }
}

fn toggle(input: Option<Res<ButtonInput<KeyCode>>>, mut ui: ResMut<AvalancheUi>) {
    if input.is_some_and(|i| i.just_pressed(ui.toggle_key)) {
        ui.visible = !ui.visible;
    }
}

fn stats_readback(mut ui: ResMut<AvalancheUi>, mut readback: ResMut<SimReadback>) {
    match (ui.visible, ui.readback_ours, ui.stats_readback) {
        (true, false, Some(interval)) if !readback.enabled => {
            *readback = SimReadback { enabled: true, interval };
            ui.readback_ours = true;
        }
        (false, true, _) => {
            readback.enabled = false;
            ui.readback_ours = false;
        }
        _ => {}
    }
}

fn measure_rate(time: Res<Time<Real>>, stats: Res<SimStats>, mut rate: ResMut<StepRate>) {
    let now = time.elapsed_secs_f64();
    match rate.last {
        Some((t0, s0)) if now - t0 >= 0.5 => {
            rate.substeps_per_second = stats.substeps.saturating_sub(s0) as f64 / (now - t0);
            rate.last = Some((now, stats.substeps));
        }
        None => rate.last = Some((now, stats.substeps)),
        _ => {}
    }
}
