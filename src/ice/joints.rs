//! Breakable joints: a rapier impulse joint that is removed once the force or torque it carries
//! exceeds its strength.

use bevy::prelude::*;
use bevy_rapier3d::plugin::context::{RapierContextJoints, RapierContextSimulation};
use bevy_rapier3d::prelude::*;

/// Put beside an [`ImpulseJoint`]: the joint breaks (its entity is despawned) when, after a physics
/// step, the constraint force exceeds `max_force` (N) or the torque exceeds `max_torque` (N·m).
#[derive(Component, Reflect, Clone, Copy, Debug, PartialEq)]
#[reflect(Component)]
pub struct BreakableJoint {
    /// The joint breaks when its solver force exceeds this (N).
    pub max_force: f32,
    /// The joint breaks when its solver torque exceeds this (N·m).
    pub max_torque: f32,
}

/// The force (N) and torque (N·m) a joint carried in the last physics step.
#[derive(Component, Reflect, Clone, Copy, Debug, Default, PartialEq)]
#[reflect(Component)]
pub struct JointLoad {
    /// Magnitude of the joint's last solver force (N).
    pub force: f32,
    /// Magnitude of the joint's last solver torque (N·m).
    pub torque: f32,
}

/// Sent when a breakable joint snaps.
#[derive(Message, Clone, Copy, Debug)]
pub struct JointBroken {
    /// The joint entity (now despawned).
    pub joint: Entity,
    /// The two bodies it held.
    pub bodies: (Entity, Entity),
    /// What it carried when it broke.
    pub load: JointLoad,
}

/// Counts of the ice scene, for HUDs and the panel.
#[derive(Resource, Reflect, Clone, Copy, Debug, Default, PartialEq)]
#[reflect(Resource)]
pub struct IceStats {
    /// Slates alive.
    pub slates: u32,
    /// Joints still holding.
    pub joints_intact: u32,
    /// Joints broken so far.
    pub joints_broken: u32,
}

/// A breakable joint as `break_joints` reads it.
type JointState<'a> = (Entity, &'a RapierImpulseJointHandle, &'a BreakableJoint, &'a ImpulseJoint, &'a ChildOf, Option<&'a mut JointLoad>);

/// Measures every breakable joint's load from rapier's solver impulses and breaks the overloaded
/// (after the physics step, before the writeback).
pub fn break_joints(
    mut commands: Commands,
    contexts: Query<(&RapierContextJoints, &RapierContextSimulation)>,
    mut joints: Query<JointState>,
    mut broken: MessageWriter<JointBroken>,
    mode: Res<TimestepMode>,
    mut stats: ResMut<IceStats>,
    slates: Query<(), With<super::IceSlate>>,
) {
    stats.slates = slates.iter().count() as u32;
    stats.joints_intact = joints.iter().count() as u32;
    let Ok((set, simulation)) = contexts.single() else { return };
    // Rapier stores the impulse of its last solver iteration: the step is split into bevy_rapier's
    // substeps, each into the solver's iterations.
    let substeps = match *mode {
        TimestepMode::Fixed { substeps, .. } | TimestepMode::Variable { substeps, .. } | TimestepMode::Interpolated { substeps, .. } => substeps,
    };
    let ip = &simulation.integration_parameters;
    let dt = ip.dt / (substeps.max(1) * ip.num_solver_iterations.max(1)) as f32;
    if !(dt > 0.0) {
        return;
    }
    for (entity, handle, strength, joint, parent, stored) in &mut joints {
        let Some(j) = set.impulse_joints.get(handle.0) else { continue };
        let i = j.impulses;
        let load = JointLoad { force: Vec3::new(i[0], i[1], i[2]).length() / dt, torque: Vec3::new(i[3], i[4], i[5]).length() / dt };
        match stored {
            Some(mut stored) => *stored = load,
            None => {
                commands.entity(entity).insert(load);
            }
        }
        if load.force > strength.max_force || load.torque > strength.max_torque {
            commands.entity(entity).despawn();
            broken.write(JointBroken { joint: entity, bodies: (joint.parent, parent.parent()), load });
            stats.joints_broken += 1;
            stats.joints_intact -= 1;
        }
    }
}
