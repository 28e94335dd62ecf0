//! Bevy's default plugins set up for running without a window (tools, tests, servers, CI):
//! rendering and compute still run, on a real GPU or a software Vulkan driver such as lavapipe.

use std::time::Duration;

use bevy::app::{PluginGroupBuilder, PluginsState, ScheduleRunnerPlugin};
use bevy::prelude::*;
use bevy::render::RenderPlugin;
use bevy::render::pipelined_rendering::PipelinedRenderingPlugin;
use bevy::window::ExitCondition;
use bevy::winit::WinitPlugin;

/// `DefaultPlugins` with no window or event loop, synchronous pipeline compilation and no
/// pipelined rendering (what software drivers need); `App::run` loops until an `AppExit`.
pub fn headless_plugins() -> PluginGroupBuilder {
    DefaultPlugins
        .set(WindowPlugin { primary_window: None, exit_condition: ExitCondition::DontExit, ..default() })
        .set(RenderPlugin { synchronous_pipeline_compilation: true, ..default() })
        .disable::<WinitPlugin>()
        .disable::<PipelinedRenderingPlugin>()
        .add(ScheduleRunnerPlugin::run_loop(Duration::ZERO))
}

/// Finishes plugin set-up (waiting for the renderer) so the app can be driven with `update()`.
pub fn finish_for_manual_updates(app: &mut App) {
    while app.plugins_state() == PluginsState::Adding {
        bevy::tasks::tick_global_task_pools_on_main_thread();
    }
    app.finish();
    app.cleanup();
}
