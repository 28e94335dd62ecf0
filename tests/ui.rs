//! The parameter panel in a headless app on lavapipe.

use bevy::camera::RenderTarget;
use bevy::prelude::*;
use bevy::render::render_resource::TextureFormat;
use bevy_avalanche::headless::{finish_for_manual_updates, headless_plugins};
use bevy_avalanche::prelude::*;
use bevy_avalanche::ui::AvalancheUi;
use bevy_egui::{EguiContext, PrimaryEguiContext, egui};

#[test]
fn the_panel_runs_headless_edits_nothing_by_itself_and_reports_bad_presets() {
    let mut app = App::new();
    app.add_plugins((headless_plugins().disable::<bevy::log::LogPlugin>(), AvalanchePlugins, AvalancheUiPlugin));
    app.insert_resource(SimConfig { capacity: 2048, grid_dims: UVec3::new(64, 32, 64), ..default() });
    app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().mode = ClockMode::FixedSubsteps(2);
    let world = app.world_mut();
    let handle = world.resource_mut::<Assets<Heightmap>>().add(Heightmap::inclined(64, 1.0, 25f32.to_radians()));
    world.spawn(AvalancheTerrain::new(handle));
    world.spawn(ReleaseZone::rect(Vec2::new(18.0, 32.0), Vec2::new(4.0, 4.0), 2.0));
    let target = world.resource_mut::<Assets<Image>>().add(Image::new_target_texture(320, 240, TextureFormat::Rgba8UnormSrgb, None));
    world.spawn((
        Camera3d::default(),
        RenderTarget::Image(target.into()),
        Transform::from_xyz(2.0, 30.0, 32.0).looking_at(Vec3::new(30.0, 10.0, 32.0), Vec3::Y),
        SnowRendering::default(),
    ));
    finish_for_manual_updates(&mut app);
    let dem = *app.world().resource::<DemParams>();
    for _ in 0..12 {
        app.update();
    }
    assert!(app.world().resource::<SimStats>().substeps >= 20, "the simulation ran under the panel");
    assert_eq!(*app.world().resource::<DemParams>(), dem, "drawing the panel changed no coefficient");
    let ctx = app
        .world_mut()
        .query_filtered::<&mut EguiContext, With<PrimaryEguiContext>>()
        .single_mut(app.world_mut())
        .expect("egui attached a primary context to the camera")
        .get_mut()
        .clone();
    let panel = ctx.memory(|m| m.area_rect(egui::Id::new("Avalanche")));
    assert!(panel.is_some_and(|r| r.width() > 100.0 && r.height() > 100.0), "the panel was laid out: {panel:?}");

    let dir = std::env::temp_dir().join(format!("avalanche-ui-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join("broken.ron"), "(dem: (spring: -5.0").unwrap();
    let mut ui = app.world_mut().resource_mut::<AvalancheUi>();
    ui.preset_dir = dir.clone();
    app.world_mut().write_message(LoadPreset(dir.join("broken.ron")));
    for _ in 0..3 {
        app.update();
    }
    let message = app.world().resource::<AvalancheUi>().message.clone().unwrap_or_default();
    assert!(message.contains("broken.ron"), "the panel shows the failure: {message:?}");
    assert_eq!(*app.world().resource::<DemParams>(), dem, "the current values are kept");
    std::fs::remove_dir_all(dir).ok();
}
