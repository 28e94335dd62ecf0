//! Coefficient sets as RON files (`assets/presets/`): save the current set, load one back.
//! A file that does not parse or holds an invalid coefficient is rejected with a message and the
//! current values are kept.

use std::path::{Path, PathBuf};

use bevy::prelude::*;

use crate::AvalancheSystems;
use crate::params::{DemParams, SnowPreset, TerrainContact};

/// Why a preset file was not used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("preset {path}: {message}")]
pub struct PresetError {
    pub path: String,
    pub message: String,
}

fn preset_err(path: &Path, message: impl Into<String>) -> PresetError {
    PresetError { path: path.display().to_string(), message: message.into() }
}

impl SnowPreset {
    /// Parses and validates a preset file's text.
    pub fn from_ron(text: &str, path: &Path) -> Result<Self, PresetError> {
        let preset: SnowPreset = ron::from_str(text).map_err(|e| preset_err(path, e.to_string()))?;
        preset.dem.validate().map_err(|e| preset_err(path, e.to_string()))?;
        preset.terrain.validate().map_err(|e| preset_err(path, e.to_string()))?;
        Ok(preset)
    }

    pub fn load(path: &Path) -> Result<Self, PresetError> {
        let text = std::fs::read_to_string(path).map_err(|e| preset_err(path, e.to_string()))?;
        Self::from_ron(&text, path)
    }

    pub fn to_ron(&self) -> String {
        ron::ser::to_string_pretty(self, ron::ser::PrettyConfig::default()).expect("presets serialise")
    }

    pub fn save(&self, path: &Path) -> Result<(), PresetError> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|e| preset_err(path, e.to_string()))?;
        }
        std::fs::write(path, self.to_ron()).map_err(|e| preset_err(path, e.to_string()))
    }
}

/// Ask to load a preset file into [`DemParams`] and [`TerrainContact`].
#[derive(Message, Clone, Debug)]
pub struct LoadPreset(pub PathBuf);

/// Ask to save the current coefficients to a preset file.
#[derive(Message, Clone, Debug)]
pub struct SavePreset(pub PathBuf);

/// Sent when a preset could not be loaded or saved (also logged).
#[derive(Message, Clone, Debug)]
pub struct PresetFailed(pub PresetError);

/// Handles [`LoadPreset`] and [`SavePreset`] before the coefficients are validated.
pub struct PresetPlugin;

impl Plugin for PresetPlugin {
    fn build(&self, app: &mut App) {
        app.add_message::<LoadPreset>()
            .add_message::<SavePreset>()
            .add_message::<PresetFailed>()
            .add_systems(PostUpdate, presets_io.before(AvalancheSystems::Params));
    }
}

fn presets_io(
    mut loads: MessageReader<LoadPreset>,
    mut saves: MessageReader<SavePreset>,
    mut failed: MessageWriter<PresetFailed>,
    mut dem: ResMut<DemParams>,
    mut terrain: ResMut<TerrainContact>,
) {
    for LoadPreset(path) in loads.read() {
        match SnowPreset::load(path) {
            Ok(p) => {
                *dem = p.dem;
                *terrain = p.terrain;
                info!("loaded preset {}", path.display());
            }
            Err(e) => {
                warn!("{e}; keeping the current coefficients");
                failed.write(PresetFailed(e));
            }
        }
    }
    for SavePreset(path) in saves.read() {
        if let Err(e) = (SnowPreset { dem: *dem, terrain: *terrain }).save(path) {
            warn!("{e}");
            failed.write(PresetFailed(e));
        }
    }
}
