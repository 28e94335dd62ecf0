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

fn app() -> App {
    let mut app = App::new();
    app.add_plugins((MinimalPlugins, AvalancheCorePlugin, PresetPlugin));
    app.update();
    app
}

fn failures(app: &mut App) -> Vec<String> {
    app.world_mut().resource_mut::<Messages<PresetFailed>>().drain().map(|f| f.0.to_string()).collect()
}

#[test]
fn loading_a_preset_changes_the_simulation_and_bad_files_keep_the_current_values() {
    let dir = std::env::temp_dir().join(format!("avalanche_presets_{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut app = app();
    app.world_mut().write_message(LoadPreset("assets/presets/wet_slushy.ron".into()));
    app.update();
    assert!(failures(&mut app).is_empty());
    assert_eq!(app.world().resource::<ActiveParams>().dem, SnowPreset::WET_SLUSHY.dem, "validated into the active set");

    std::fs::write(dir.join("corrupt.ron"), "(dem: (spring: 1e5, damping").unwrap();
    let mut bad = SnowPreset::DRY_ICY.to_ron();
    bad = bad.replacen("restitution: 0.2", "restitution: 3.0", 1);
    std::fs::write(dir.join("invalid.ron"), bad).unwrap();
    for (name, expect) in [("corrupt.ron", "corrupt.ron"), ("invalid.ron", "restitution"), ("missing.ron", "missing.ron")] {
        app.world_mut().write_message(LoadPreset(dir.join(name)));
        app.update();
        let f = failures(&mut app);
        assert!(f.len() == 1 && f[0].contains(expect), "{name}: {f:?}");
        assert_eq!(*app.world().resource::<DemParams>(), SnowPreset::WET_SLUSHY.dem, "{name}: current values kept");
        assert_eq!(*app.world().resource::<TerrainContact>(), SnowPreset::WET_SLUSHY.terrain);
    }

    app.world_mut().resource_mut::<DemParams>().spring = 7.5e4;
    app.world_mut().write_message(SavePreset(dir.join("mine.ron")));
    app.update();
    assert_eq!(SnowPreset::load(&dir.join("mine.ron")).unwrap().dem.spring, 7.5e4, "save then load round-trips");
    let _ = std::fs::remove_dir_all(dir);
}
