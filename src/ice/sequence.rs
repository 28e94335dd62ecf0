//! The scripted ice-fall: held slates break loose at `break_at`, the snow is released at `release_at`
//! (seconds of avalanche time).

use bevy::prelude::*;
use bevy_rapier3d::prelude::*;

use crate::clock::AvalancheSim;
use crate::sim::spawn::ReleaseZone;

/// A slate held in place (a fixed rapier body) until the sequence lets it go.
#[derive(Component, Debug, Clone, Copy, Default)]
pub struct HeldSlate;

/// The scene's script. Re-arm by setting the flags back to false (and resetting the bodies).
#[derive(Resource, Reflect, Clone, Debug)]
#[reflect(Resource)]
pub struct IceSequence {
    /// When the held slates become dynamic (s).
    pub break_at: f32,
    /// When `release` is spawned (s).
    pub release_at: f32,
    /// The release zone spawned at `release_at`.
    #[reflect(ignore)]
    pub release: Option<ReleaseZone>,
    /// The held slates have been let go.
    pub broken: bool,
    /// The snow has been released.
    pub released: bool,
}

/// Runs the script on the avalanche clock.
pub fn run_sequence(mut commands: Commands, sequence: Option<ResMut<IceSequence>>, clock: Res<Time<AvalancheSim>>, held: Query<Entity, With<HeldSlate>>) {
    let Some(mut seq) = sequence else { return };
    let t = clock.elapsed_secs();
    if !seq.broken && t >= seq.break_at {
        for entity in &held {
            commands.entity(entity).remove::<HeldSlate>().insert(RigidBody::Dynamic);
        }
        seq.broken = true;
        info!("ice sequence: the shelf breaks loose at {t:.2} s");
    }
    if !seq.released && t >= seq.release_at {
        if let Some(zone) = seq.release.clone() {
            commands.spawn(zone);
        }
        seq.released = true;
        info!("ice sequence: snow released at {t:.2} s");
    }
}
