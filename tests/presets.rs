//! Preset files: the shipped ones, loading into the resources, rejection of bad files.

use std::path::Path;

use bevy::prelude::*;
use bevy_avalanche::AvalancheCorePlugin;
use bevy_avalanche::params::{ActiveParams, DemParams, SnowPreset, TerrainContact};
use bevy_avalanche::presets::{LoadPreset, PresetFailed, PresetPlugin, SavePreset};

#[test]
fn shipped_presets_are_the_built_in_ones() {
    for (file, preset) in [
        ("assets/presets/dry_icy.ron", SnowPreset::DRY_ICY),
        ("assets/presets/wet_slushy.ron", SnowPreset::WET_SLUSHY),
        ("assets/presets/paper.ron", SnowPreset::PAPER),
    ] {
        assert_eq!(SnowPreset::load(Path::new(file)).unwrap(), preset, "{file}");
    }
}

#[test]
fn a_preset_written_before_the_granular_law_loads_as_the_paper_model() {
    let old = "(dem: (spring: 200000.0, damping: 1700.0, shear: 500.0, attraction: 0.0), terrain: (restitution: 0.2, \
               friction_law: Viscous, friction: 0.3, coulomb_mu: 0.2, voellmy_xi: 2000.0, attraction: 0.5, attraction_range: 0.25))";
    let preset = SnowPreset::from_ron(old, Path::new("old.ron")).unwrap();
    assert_eq!(preset.dem.model, bevy_avalanche::params::ContactModel::Paper);
    assert_eq!(preset, SnowPreset::PAPER, "the paper preset is the one such files held");
}

/// An app whose asset folder is a fresh temporary one holding the shipped wet preset.
fn app(name: &str) -> (App, std::path::PathBuf) {
    let dir = std::env::temp_dir().join(format!("avalanche_presets_{name}_{}", std::process::id()));
    std::fs::create_dir_all(dir.join("presets")).unwrap();
    std::fs::copy("assets/presets/wet_slushy.ron", dir.join("presets/wet_slushy.ron")).unwrap();
    let mut app = App::new();
    app.add_plugins((MinimalPlugins, AssetPlugin { file_path: dir.display().to_string(), ..default() }, AvalancheCorePlugin, PresetPlugin));
    app.update();
    (app, dir)
}

fn failures(app: &mut App) -> Vec<String> {
    app.world_mut().resource_mut::<Messages<PresetFailed>>().drain().map(|f| f.0.to_string()).collect()
}

/// Updates until `done` holds (asset loads finish on the IO task pool), at most a few seconds.
fn update_until(app: &mut App, mut done: impl FnMut(&mut App) -> bool) {
    for _ in 0..500 {
        app.update();
        if done(app) {
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    panic!("timed out");
}

#[test]
fn loading_a_preset_asset_changes_the_simulation_and_bad_files_keep_the_current_values() {
    let (mut app, dir) = app("load");
    app.world_mut().write_message(LoadPreset("presets/wet_slushy.ron".into()));
    update_until(&mut app, |app| *app.world().resource::<DemParams>() == SnowPreset::WET_SLUSHY.dem);
    app.update();
    assert!(failures(&mut app).is_empty());
    assert_eq!(app.world().resource::<ActiveParams>().dem, SnowPreset::WET_SLUSHY.dem, "validated into the active set");

    std::fs::write(dir.join("presets/corrupt.ron"), "(dem: (spring: 1e5, damping").unwrap();
    let mut bad = SnowPreset::DRY_ICY.to_ron();
    bad = bad.replacen("restitution: 0.2", "restitution: 3.0", 1);
    std::fs::write(dir.join("presets/invalid.ron"), bad).unwrap();
    for (name, expect) in [("corrupt.ron", "corrupt.ron"), ("invalid.ron", "restitution"), ("missing.ron", "missing.ron")] {
        app.world_mut().write_message(LoadPreset(format!("presets/{name}").into()));
        let mut f = Vec::new();
        update_until(&mut app, |app| {
            f.extend(failures(app));
            !f.is_empty()
        });
        assert!(f.len() == 1 && f[0].contains(expect), "{name}: {f:?}");
        assert_eq!(*app.world().resource::<DemParams>(), SnowPreset::WET_SLUSHY.dem, "{name}: current values kept");
        assert_eq!(*app.world().resource::<TerrainContact>(), SnowPreset::WET_SLUSHY.terrain);
    }

    // Saved through the asset source, loaded back as an asset.
    app.world_mut().resource_mut::<DemParams>().spring = 7.5e4;
    app.world_mut().write_message(SavePreset("presets/mine.ron".into()));
    app.update();
    assert!(failures(&mut app).is_empty());
    assert_eq!(SnowPreset::load(&dir.join("presets/mine.ron")).unwrap().dem.spring, 7.5e4, "saved under the asset folder");
    assert!(!dir.join("presets/mine.ron.tmp").exists(), "written whole, then renamed over the preset");
    app.world_mut().resource_mut::<DemParams>().spring = 1.0e5;
    app.world_mut().write_message(LoadPreset("presets/mine.ron".into()));
    update_until(&mut app, |app| app.world().resource::<DemParams>().spring == 7.5e4);
    let _ = std::fs::remove_dir_all(dir);
}

/// Asking again for a preset that is loaded reads its file afresh (the path hot reload takes when
/// the asset server watches): edits to the file since reach the coefficients.
#[test]
fn asking_again_for_a_loaded_preset_applies_what_its_file_holds_now() {
    let (mut app, dir) = app("reload");
    app.world_mut().write_message(LoadPreset("presets/wet_slushy.ron".into()));
    update_until(&mut app, |app| *app.world().resource::<DemParams>() == SnowPreset::WET_SLUSHY.dem);
    let edited = SnowPreset { dem: DemParams { spring: 9.0e4, ..SnowPreset::WET_SLUSHY.dem }, ..SnowPreset::WET_SLUSHY };
    std::fs::write(dir.join("presets/wet_slushy.ron"), edited.to_ron()).unwrap();
    app.world_mut().resource_mut::<DemParams>().spring = 1.0e5;
    app.world_mut().write_message(LoadPreset("presets/wet_slushy.ron".into()));
    update_until(&mut app, |app| app.world().resource::<DemParams>().spring == 9.0e4);
    assert!(failures(&mut app).is_empty());
    let _ = std::fs::remove_dir_all(dir);
}

/// Preset paths cannot leave the asset folder: saving or loading an absolute path or one that
/// climbs out with `..` is refused with a message naming it, and nothing is written outside.
#[test]
fn preset_paths_outside_the_asset_folder_are_refused() {
    let (mut app, dir) = app("confined");
    let outside = dir.parent().unwrap().join(format!("avalanche_escaped_{}.ron", std::process::id()));
    let escape = std::path::PathBuf::from("..").join(outside.file_name().unwrap());
    app.world_mut().write_message(SavePreset(escape.clone()));
    app.world_mut().write_message(SavePreset(outside.clone()));
    app.update();
    let refused = failures(&mut app);
    assert_eq!(refused.len(), 2, "{refused:?}");
    assert!(refused[0].contains(&escape.display().to_string()) && refused[0].contains("inside the asset folder"), "{}", refused[0]);
    assert!(!outside.exists(), "nothing written outside the asset folder");
    let spring = app.world().resource::<DemParams>().spring;
    app.world_mut().write_message(LoadPreset("presets/../../etc/passwd".into()));
    app.world_mut().write_message(LoadPreset(dir.join("presets/wet_slushy.ron")));
    app.update();
    assert_eq!(failures(&mut app).len(), 2, "both loads refused");
    for _ in 0..20 {
        app.update();
    }
    assert_eq!(app.world().resource::<DemParams>().spring, spring, "the coefficients kept");
    let _ = std::fs::remove_dir_all(dir);
}
