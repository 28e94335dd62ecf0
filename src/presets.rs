//! Coefficient sets as RON files (`assets/presets/`): Bevy assets ([`SnowPreset`], read by
//! [`SnowPresetLoader`]) applied to [`DemParams`] and [`TerrainContact`], and saved back through
//! the default asset source's writer. A file that does not parse or holds an invalid coefficient
//! fails to load with a message naming it, and the current values are kept.
//!
//! Where the asset server watches its files (Bevy's `file_watcher` feature), editing the active
//! preset's file applies it again.

use std::path::{Path, PathBuf};

use bevy::asset::io::Reader;
use bevy::asset::{AssetEventSystems, AssetLoader, AssetPath, LoadContext, LoadState};
use bevy::prelude::*;

use crate::AvalancheSystems;
use crate::params::{DemParams, SnowPreset, TerrainContact};

/// Why a preset file was not used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("preset {path}: {message}")]
pub struct PresetError {
    /// The file (an asset path, or the file system path for [`SnowPreset::load`]).
    pub path: String,
    /// What is wrong with it.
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

    /// Reads a preset file from the file system, outside Bevy's asset server (tools, tests).
    pub fn load(path: &Path) -> Result<Self, PresetError> {
        let text = std::fs::read_to_string(path).map_err(|e| preset_err(path, e.to_string()))?;
        Self::from_ron(&text, path)
    }

    /// The file's text.
    #[allow(clippy::expect_used, reason = "plain numbers and enums always serialise")]
    pub fn to_ron(&self) -> String {
        ron::ser::to_string_pretty(self, ron::ser::PrettyConfig::default()).expect("presets serialise")
    }
}

/// Reads `.ron` preset files into [`SnowPreset`] assets, validated. Other crates may load other
/// types from `.ron` too: load presets typed (`asset_server.load::<SnowPreset>(path)`) and Bevy
/// picks this loader by asset type.
#[derive(Default, TypePath)]
pub struct SnowPresetLoader;

impl AssetLoader for SnowPresetLoader {
    type Asset = SnowPreset;
    type Settings = ();
    type Error = PresetError;

    async fn load(&self, reader: &mut dyn Reader, _: &(), load_context: &mut LoadContext<'_>) -> Result<SnowPreset, PresetError> {
        let path = load_context.path().path().to_path_buf();
        let mut bytes = Vec::new();
        reader.read_to_end(&mut bytes).await.map_err(|e| preset_err(&path, e.to_string()))?;
        let text = std::str::from_utf8(&bytes).map_err(|e| preset_err(&path, format!("not text: {e}")))?;
        SnowPreset::from_ron(text, &path)
    }

    fn extensions(&self) -> &[&str] {
        &["ron"]
    }
}

/// Ask to load a preset into [`DemParams`] and [`TerrainContact`]: an asset path
/// (`presets/wet_slushy.ron`, under the asset folder; absolute paths and `..` are refused with a
/// [`PresetFailed`]). The file is read afresh each time it is asked for, and applied once loaded.
#[derive(Message, Clone, Debug)]
pub struct LoadPreset(pub PathBuf);

/// Ask to save the current coefficients as a preset: an asset path, written through the default
/// asset source (the file under the asset folder; absolute paths and `..` are refused with a
/// [`PresetFailed`]).
#[derive(Message, Clone, Debug)]
pub struct SavePreset(pub PathBuf);

/// Sent when a preset could not be loaded or saved (also logged).
#[derive(Message, Clone, Debug)]
pub struct PresetFailed(pub PresetError);

/// The preset last asked for; it applies again whenever its asset changes (hot reload).
#[derive(Resource, Default, Debug)]
pub struct ActivePreset {
    /// Its asset path and handle.
    pub preset: Option<(PathBuf, Handle<SnowPreset>)>,
    /// Waiting for a load that was asked for (a failure is reported once).
    pending: bool,
}

/// Handles [`LoadPreset`] and [`SavePreset`] before the coefficients are validated.
pub struct PresetPlugin;

impl Plugin for PresetPlugin {
    fn build(&self, app: &mut App) {
        app.init_asset::<SnowPreset>()
            .init_asset_loader::<SnowPresetLoader>()
            .init_resource::<ActivePreset>()
            .add_message::<LoadPreset>()
            .add_message::<SavePreset>()
            .add_message::<PresetFailed>()
            // A preset applies in the frame its asset event is sent, before validation.
            .add_systems(PostUpdate, (request_presets, apply_presets, save_presets).chain().after(AssetEventSystems).before(AvalancheSystems::Params));
    }
}

/// Preset paths stay inside the asset folder: a path that is absolute or climbs out with `..`
/// is refused (asset paths are relative to the asset source's root).
fn confined(path: &Path) -> Result<(), PresetError> {
    use std::path::Component;
    match path.components().find(|c| !matches!(c, Component::Normal(_) | Component::CurDir)) {
        Some(_) => Err(preset_err(path, "a preset path must stay inside the asset folder (no absolute path, no `..`)")),
        None if path.as_os_str().is_empty() => Err(preset_err(path, "an empty preset path")),
        None => Ok(()),
    }
}

fn request_presets(
    mut loads: MessageReader<LoadPreset>,
    server: Res<AssetServer>,
    presets: Res<Assets<SnowPreset>>,
    mut active: ResMut<ActivePreset>,
    mut failed: MessageWriter<PresetFailed>,
) {
    for LoadPreset(path) in loads.read() {
        if let Err(e) = confined(path) {
            warn!("{e}; keeping the current coefficients");
            failed.write(PresetFailed(e));
            continue;
        }
        let handle: Handle<SnowPreset> = server.load(AssetPath::from_path(path).into_owned());
        if presets.contains(&handle) {
            // Loaded before: read the file again, so what is applied is what it holds now.
            server.reload(AssetPath::from_path(path).into_owned());
        }
        *active = ActivePreset { preset: Some((path.clone(), handle)), pending: true };
    }
}

/// Applies the active preset when it (re)loads; reports a failed load once.
fn apply_presets(
    mut events: MessageReader<AssetEvent<SnowPreset>>,
    presets: Res<Assets<SnowPreset>>,
    server: Res<AssetServer>,
    mut active: ResMut<ActivePreset>,
    mut failed: MessageWriter<PresetFailed>,
    mut dem: ResMut<DemParams>,
    mut terrain: ResMut<TerrainContact>,
) {
    let Some((path, handle)) = active.preset.clone() else { return };
    let changed = events.read().any(|e| matches!(e, AssetEvent::LoadedWithDependencies { id } | AssetEvent::Modified { id } if *id == handle.id()));
    if changed && let Some(preset) = presets.get(&handle) {
        *dem = preset.dem;
        *terrain = preset.terrain;
        active.pending = false;
        info!("applied preset {}", path.display());
    } else if active.pending
        && let Some(LoadState::Failed(err)) = server.get_load_state(&handle)
    {
        active.pending = false;
        let e = preset_err(&path, err.to_string());
        warn!("{e}; keeping the current coefficients");
        failed.write(PresetFailed(e));
    }
}

/// Writes `bytes` to `path` through an asset source's writer as a whole: into `<path>.tmp`, then
/// renamed over `path`, so a crash while saving leaves the old preset or the new, never a
/// truncated one.
async fn write_replacing(writer: &dyn bevy::asset::io::ErasedAssetWriter, path: &Path, bytes: &[u8]) -> Result<(), String> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    writer.write_bytes(&tmp, bytes).await.map_err(|e| e.to_string())?;
    writer.rename(&tmp, path).await.map_err(|e| e.to_string())
}

fn save_presets(
    mut saves: MessageReader<SavePreset>,
    server: Res<AssetServer>,
    dem: Res<DemParams>,
    terrain: Res<TerrainContact>,
    mut failed: MessageWriter<PresetFailed>,
) {
    for SavePreset(path) in saves.read() {
        let text = SnowPreset { dem: *dem, terrain: *terrain }.to_ron();
        let written = confined(path).map_err(|e| e.message).and_then(|()| {
            server
                .get_source(bevy::asset::io::AssetSourceId::Default)
                .map_err(|e| e.to_string())
                .and_then(|source| source.writer().map_err(|e| e.to_string()))
                .and_then(|writer| bevy::tasks::block_on(write_replacing(writer, path, text.as_bytes())))
        });
        match written {
            Ok(()) => info!("saved preset {}", path.display()),
            Err(message) => {
                let e = preset_err(path, message);
                warn!("{e}");
                failed.write(PresetFailed(e));
            }
        }
    }
}
