//! The parameter panel in a headless app on lavapipe.

use avalanche_examples::headless::{finish_for_manual_updates, headless_plugins};
use bevy::camera::RenderTarget;
use bevy::prelude::*;
use bevy::render::render_resource::TextureFormat;
use bevy_avalanche::prelude::*;
use bevy_avalanche::ui::AvalancheUi;
use bevy_egui::{EguiContext, PrimaryEguiContext, egui};

#[test]
fn the_panel_runs_headless_edits_nothing_by_itself_and_reports_bad_presets() {
    let dir = std::env::temp_dir().join(format!("avalanche-ui-{}", std::process::id()));
    std::fs::create_dir_all(dir.join("presets")).unwrap();
    std::fs::write(dir.join("presets/broken.ron"), "(dem: (spring: -5.0").unwrap();
    let mut app = App::new();
    let assets = AssetPlugin { file_path: dir.display().to_string(), ..default() };
    app.add_plugins((headless_plugins().set(assets).disable::<bevy::log::LogPlugin>(), AvalanchePlugins, AvalancheUiPlugin));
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
    for _ in 0..40 {
        app.update();
    }
    let stats = app.world().resource::<SimStats>();
    assert!(stats.substeps >= 20, "the simulation ran under the panel");
    assert!(app.world().resource::<SimReadback>().enabled, "the panel reads statistics back");
    assert!(stats.live > 0 && stats.kinetic_energy > 0.0, "live statistics: {stats:?}");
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

    let preset_dir = app.world().resource::<AvalancheUi>().preset_dir.clone();
    app.world_mut().write_message(LoadPreset(preset_dir.join("broken.ron")));
    for _ in 0..200 {
        app.update();
        if app.world().resource::<AvalancheUi>().message.is_some() {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let message = app.world().resource::<AvalancheUi>().message.clone().unwrap_or_default();
    assert!(message.contains("broken.ron"), "the panel shows the failure: {message:?}");
    assert_eq!(*app.world().resource::<DemParams>(), dem, "the current values are kept");
    std::fs::remove_dir_all(dir).ok();
}

mod ordering {
    use std::sync::{Arc, Mutex};

    use avalanche_examples::headless::{finish_for_manual_updates, headless_plugins};
    use bevy::camera::RenderTarget;
    use bevy::prelude::*;
    use bevy::render::render_resource::TextureFormat;
    use bevy::render::view::screenshot::{Screenshot, ScreenshotCaptured};
    use bevy_avalanche::prelude::*;
    use bevy_avalanche::ui::AvalancheUi;
    use bevy_egui::{EguiContext, PrimaryEguiContext, egui};

    const W: u32 = 640;
    const H: u32 = 240;

    fn capture(app: &mut App, target: &Handle<Image>) -> Vec<[u8; 4]> {
        let slot: Arc<Mutex<Option<Image>>> = Arc::default();
        let out = slot.clone();
        app.world_mut().spawn(Screenshot::image(target.clone())).observe(move |e: On<ScreenshotCaptured>| {
            *out.lock().unwrap() = Some(e.image.clone());
        });
        for _ in 0..10 {
            app.update();
            if let Some(image) = slot.lock().unwrap().take() {
                return image.data.expect("pixels").chunks(4).map(|c| [c[0], c[1], c[2], c[3]]).collect();
            }
        }
        panic!("no screenshot");
    }

    fn set_glitter(app: &mut App, camera: Entity, on: bool) {
        if on {
            app.world_mut().entity_mut(camera).insert(SnowGlitter { intensity: 4.0, density: 1.0, sharpness: 4.0, size: 0.05, roughness: 1.0 });
        } else {
            app.world_mut().entity_mut(camera).remove::<SnowGlitter>();
        }
    }

    #[test]
    fn the_panel_is_drawn_after_the_glitter() {
        panel_over_glitter(false);
    }

    /// The same over an HDR camera (`Hdr`: a float main texture, tonemapped into the target).
    #[test]
    fn the_panel_is_drawn_over_an_hdr_camera() {
        panel_over_glitter(true);
    }

    /// The panel shows over the snow, the glitter sparkles beside it and never on it.
    fn panel_over_glitter(hdr: bool) {
        let mut app = App::new();
        app.add_plugins((headless_plugins().disable::<bevy::log::LogPlugin>(), AvalanchePlugins, AvalancheUiPlugin));
        app.insert_resource(SimConfig { capacity: 8192, grid_dims: UVec3::new(64, 32, 64), ..default() });
        app.insert_resource(MesherSettings { dims: UVec3::splat(32), voxel_size: 0.75, ..default() });
        app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().mode = ClockMode::FixedSubsteps(2);
        let world = app.world_mut();
        let handle = world.resource_mut::<Assets<Heightmap>>().add(Heightmap::flat(64, 1.0, 0.0));
        world.spawn(AvalancheTerrain::new(handle));
        // A wide slab straight below the camera fills the picture with snow.
        world.spawn(ReleaseZone::rect(Vec2::new(32.0, 32.0), Vec2::new(30.0, 14.0), 1.0));
        world.spawn((
            DirectionalLight { illuminance: 8000.0, ..default() },
            Transform::from_xyz(20.0, 50.0, 60.0).looking_at(Vec3::new(32.0, 0.0, 32.0), Vec3::Y),
        ));
        let target = world.resource_mut::<Assets<Image>>().add(Image::new_target_texture(W, H, TextureFormat::Rgba8UnormSrgb, None));
        let camera = world
            .spawn((
                Camera3d::default(),
                Msaa::Off,
                RenderTarget::Image(target.clone().into()),
                Transform::from_xyz(32.0, 22.0, 33.0).looking_at(Vec3::new(32.0, 0.0, 32.0), Vec3::Z),
                SnowRendering::default(),
            ))
            .id();
        if hdr {
            app.world_mut().entity_mut(camera).insert(bevy::camera::Hdr);
        }
        finish_for_manual_updates(&mut app);
        for _ in 0..6 {
            app.update();
        }
        app.world_mut().resource_mut::<Time<AvalancheSim>>().context_mut().paused = true;
        let panel = app
            .world_mut()
            .query_filtered::<&mut EguiContext, With<PrimaryEguiContext>>()
            .single_mut(app.world_mut())
            .unwrap()
            .get_mut()
            .memory(|m| m.area_rect(egui::Id::new("Avalanche")))
            .expect("the panel");
        // The title bar, inside the window's rounded corners: static text over the frame.
        let title = egui::Rect::from_min_size(panel.min + egui::vec2(10.0, 2.0), egui::vec2(panel.width() - 20.0, 16.0));
        let at = |i: usize| egui::pos2((i as u32 % W) as f32 + 0.5, (i as u32 / W) as f32 + 0.5);
        let in_title = |i: usize| title.contains(at(i));
        let beside = |i: usize| !panel.expand(2.0).contains(at(i));
        let differs = |a: &[[u8; 4]], b: &[[u8; 4]], keep: &dyn Fn(usize) -> bool| (0..a.len()).filter(|&i| keep(i) && a[i] != b[i]).count();

        app.world_mut().resource_mut::<AvalancheUi>().visible = false;
        set_glitter(&mut app, camera, true);
        let bare_glitter = capture(&mut app, &target);
        set_glitter(&mut app, camera, false);
        let bare = capture(&mut app, &target);
        let sparkles_under_title = differs(&bare_glitter, &bare, &in_title);
        assert!(sparkles_under_title > 5, "glitter shows where the title bar will be ({sparkles_under_title} pixels)");

        app.world_mut().resource_mut::<AvalancheUi>().visible = true;
        // Let egui's window fade-in finish.
        let start = std::time::Instant::now();
        while start.elapsed().as_secs_f32() < 1.0 {
            app.update();
        }
        let panel_plain = capture(&mut app, &target);
        set_glitter(&mut app, camera, true);
        let panel_glitter = capture(&mut app, &target);
        if let Ok(dir) = std::env::var("AVALANCHE_RENDER_DUMP") {
            for (name, img) in [("ui_glitter", &panel_glitter), ("ui_plain", &panel_plain), ("ui_bare_glitter", &bare_glitter)] {
                let bytes: Vec<u8> = img.iter().flatten().copied().collect();
                image::RgbaImage::from_raw(W, H, bytes).unwrap().save(format!("{dir}/{name}.png")).unwrap();
            }
        }
        assert!(differs(&panel_plain, &bare, &in_title) > 100, "the panel is drawn into the picture");
        assert!(differs(&panel_glitter, &panel_plain, &beside) > 5, "glitter still sparkles beside the panel");
        assert_eq!(differs(&panel_glitter, &panel_plain, &in_title), 0, "no glitter on the panel's title bar");
    }
}
