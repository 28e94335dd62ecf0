//! Ice slates and obstacles as rapier rigid bodies, coupled both ways with the snow (feature `rapier`).
//!
//! [`IcePlugin`] adds rapier (unless the app already has it), keeps a rapier heightfield in step with
//! the avalanche terrain, steps rapier on the avalanche clock, feeds rapier's velocities to the snow
//! colliders and the snow's impulses back to rapier, and breaks overloaded [`BreakableJoint`]s.
//! [`IceShelf`] fractures and spawns the paper's ice shelf; [`obstacles`] places trees and rocks;
//! [`IceSequence`] scripts the scene (the slates break loose, then the snow is released).

pub mod cliff;
pub mod fracture;
pub mod joints;
pub mod obstacles;
pub mod sequence;
pub mod shelf;
pub mod terrain;

use bevy::prelude::*;
use bevy_rapier3d::prelude::*;

use crate::AvalancheSystems;
use crate::clock::AvalancheSim;
use crate::coupling::{SnowBodyVelocity, SnowCollider, SnowImpulse};
pub use joints::{BreakableJoint, IceStats, JointBroken, JointLoad};
pub use sequence::IceSequence;
pub use shelf::{ICE_DENSITY, IceShelf, IceSlate};

/// Rapier bodies in the snow.
pub struct IcePlugin;

impl Plugin for IcePlugin {
    fn build(&self, app: &mut App) {
        if !app.is_plugin_added::<RapierPhysicsPlugin<NoUserData>>() {
            app.add_plugins(RapierPhysicsPlugin::<NoUserData>::default());
        }
        app.add_message::<JointBroken>()
            .init_resource::<IceStats>()
            .register_type::<IceStats>()
            .register_type::<BreakableJoint>()
            .register_type::<JointLoad>()
            .register_type::<IceSlate>()
            .register_type::<IceSequence>()
            .insert_resource(TimestepMode::Fixed { dt: 1.0 / 60.0, substeps: 1 })
            .configure_sets(PostUpdate, AvalancheSystems::Bodies.after(PhysicsSet::Writeback))
            .add_systems(PostUpdate, (follow_sim_clock, impulses_to_rapier).before(PhysicsSet::SyncBackend))
            .add_systems(PostUpdate, joints::break_joints.after(PhysicsSet::StepSimulation).before(PhysicsSet::Writeback))
            .add_systems(PostUpdate, velocities_to_snow.in_set(AvalancheSystems::Bodies).before(crate::coupling::build_bodies))
            .add_systems(Update, (terrain::sync_heightfield, sequence::run_sequence));
    }
}

/// Rapier advances by the avalanche clock's last step (paused with it).
fn follow_sim_clock(clock: Res<Time<AvalancheSim>>, mut mode: ResMut<TimestepMode>, mut configs: Query<&mut RapierConfiguration>) {
    let dt = clock.delta_secs();
    for mut config in &mut configs {
        config.physics_pipeline_active = dt > 0.0;
    }
    if dt > 0.0 {
        let substeps = (dt / (1.0 / 60.0)).ceil().max(1.0) as usize;
        *mode = TimestepMode::Fixed { dt, substeps };
    }
}

/// Snow impulses reach rapier as one-shot impulses on the next step.
fn impulses_to_rapier(mut commands: Commands, mut bodies: Query<(Entity, &mut SnowImpulse, Option<&mut ExternalImpulse>), With<RigidBody>>) {
    for (entity, mut snow, external) in &mut bodies {
        if snow.linear == Vec3::ZERO && snow.angular == Vec3::ZERO {
            continue;
        }
        let (linear, angular) = snow.take();
        match external {
            Some(mut e) => {
                e.impulse += linear;
                e.torque_impulse += angular;
            }
            None => {
                commands.entity(entity).insert(ExternalImpulse { impulse: linear, torque_impulse: angular });
            }
        }
    }
}

/// Rapier's velocities become the snow colliders' surface velocities.
fn velocities_to_snow(mut commands: Commands, mut bodies: Query<(Entity, &Velocity, Option<&mut SnowBodyVelocity>), With<SnowCollider>>) {
    for (entity, velocity, snow) in &mut bodies {
        let v = SnowBodyVelocity { linear: velocity.linear, angular: velocity.angular };
        match snow {
            Some(mut s) => *s = v,
            None => {
                commands.entity(entity).insert(v);
            }
        }
    }
}
