//! The constants the Rust side and the WGSL share, written once: each becomes a Rust `const`
//! (re-exported where it belongs) and a line of [`SHARED_WGSL`], the part every module starts
//! with. No WGSL file declares them itself (a test holds that).

/// Declares each `NAME: rust type [wgsl type] = literal;` as a Rust `pub const` and as a WGSL
/// `const` line of `SHARED_WGSL`.
macro_rules! shared_constants {
    ($($(#[$meta:meta])* $name:ident: $rty:ty [$wty:ident] = $value:literal;)+) => {
        $($(#[$meta])* pub const $name: $rty = $value;)+
        /// The WGSL declarations of every shared constant.
        pub const SHARED_WGSL: &str = concat!($("const ", stringify!($name), ": ", stringify!($wty), " = ", stringify!($value), ";\n"),+);
        /// The names of every shared constant.
        pub const SHARED_NAMES: &[&str] = &[$(stringify!($name)),+];
    };
}

shared_constants! {
    /// Threads per workgroup in every kernel.
    WORKGROUP_SIZE: u32 [u32] = 256;
    /// Elements one workgroup of the prefix scan handles.
    SCAN_BLOCK: u32 [u32] = 2048;
    /// Threads per workgroup of the step: the sorted slots of one tile, whose gathers share
    /// one staged copy of their candidates' positions (`sim::cpu::staging`).
    STEP_TILE: u32 [u32] = 64;
    /// Candidate positions a tile of the step stages in workgroup memory (16 B each): with the
    /// staging's bookkeeping (1.4 KiB), within wgpu's default 16 KiB of workgroup storage.
    STAGED_SLOTS: u32 [u32] = 928;
    /// The intervals a tile stages its candidates in before merging them: one per row (dy, dz)
    /// of the 27-cell gather and per wrap of that row in y, in z and (one cell's) in x.
    STAGE_KEYS: u32 [u32] = 72;
    /// Terrain friction law, as stored in `SimUniform::friction_law`: viscous (the paper's).
    FRICTION_VISCOUS: u32 [u32] = 0;
    /// Friction law: Coulomb.
    FRICTION_COULOMB: u32 [u32] = 1;
    /// Friction law: Voellmy.
    FRICTION_VOELLMY: u32 [u32] = 2;
    /// Friction law: samosAT.
    FRICTION_SAMOSAT: u32 [u32] = 3;
    /// The samosAT law's R_s⁰ (Sampl 2007, AvaFrame com1DFA's default).
    SAMOSAT_RS0: f32 [f32] = 0.222;
    /// samosAT's κ.
    SAMOSAT_KAPPA: f32 [f32] = 0.43;
    /// samosAT's roughness R (m).
    SAMOSAT_R: f32 [f32] = 0.05;
    /// samosAT's B.
    SAMOSAT_B: f32 [f32] = 4.13;
    /// Volume (m³) of one count of the flow depth field: a terrain cell holds up to 4.3·10⁵ m³.
    DEPTH_QUANTUM: f32 [f32] = 1e-4;
    /// A particle's neighbourhood: the particles whose centres lie within this many times their
    /// radii's sum (touching, or all but: a resting lattice's neighbours may not overlap). Baking
    /// holds a group's rest clocks as one over it, so a resting pile bakes as one; the
    /// depth-averaged basal friction opposes its mean velocity.
    NEIGHBOUR_REACH: f32 [f32] = 1.25;
    /// The gathers skip a cell of the 27 when its nearest point lies beyond the largest reach;
    /// they take its distance this much (in cells, times 1 + the position's largest coordinate
    /// in cells) nearer, hundreds of times the rounding of position / cell size, so a skipped
    /// cell never holds a particle the kernels would have counted.
    SPAN_SLACK: f32 [f32] = 1e-6;
    /// The neighbour grid's fold skew (`sim::grid`): the fold one grid length further along x
    /// lies this many cells further along the grid's wrap in height (wrapping), so fold
    /// (f_x, f_z) is shifted by 37·f_x + 11·f_z cells, distinct for the folds of a sheet a few
    /// folds across, whatever the grid's height.
    FOLD_SKEW_X: i32 [i32] = 37;
    /// The fold skew along z (see [`FOLD_SKEW_X`]).
    FOLD_SKEW_Z: i32 [i32] = 11;
    /// Baking: the longest a moving neighbour holds a resting particle's rest clock back, in rest
    /// times, so a pile bakes even while a few of its particles keep jiggling.
    REST_HOLD: f32 [f32] = 2.0;
    /// Widest footprint of a baked particle on the deposit, in terrain samples from its centre.
    BAKE_REACH: u32 [u32] = 8;
    /// Contact law, as stored in `SimUniform::contact_model`: the paper's.
    CONTACT_PAPER: u32 [u32] = 0;
    /// Contact law: the granular one.
    CONTACT_GRANULAR: u32 [u32] = 1;
    /// Contacts whose history a particle keeps (the granular law). Seven covers the 4–6 contacts
    /// of a settled random packing and the 6 of the release lattice, and keeps a particle's whole
    /// `ParticleHistory` at 128 bytes, so a million particles' history fits one 128 MiB buffer.
    /// Contacts beyond the seventh (in the gather's visiting order) start from no displacement
    /// each substep.
    CONTACT_SLOTS: usize [u32] = 7;
    /// The granular law's tangential dashpot as a fraction of the normal one: η_t = this·η_n.
    TANGENTIAL_DAMPING: f32 [f32] = 0.5;
    /// Contact tolerance of the terrain and bodies: touching within r·CONTACT_SKIN.
    CONTACT_SKIN: f32 [f32] = 1.02;
    /// Body shape: a sphere.
    SHAPE_SPHERE: u32 [u32] = 1;
    /// Body shape: a capsule.
    SHAPE_CAPSULE: u32 [u32] = 2;
    /// Body shape: a convex hull.
    SHAPE_CONVEX: u32 [u32] = 3;
    /// Body flag: dynamic (receives impulses).
    BODY_DYNAMIC: u32 [u32] = 1;
    /// Largest magnitude, in quanta, that one contact adds to an impulse sum; keeps a single wild
    /// contact from overflowing the 32-bit accumulator.
    MAX_CONTACT_QUANTA: f32 [f32] = 16777216.0;
    /// Sample corners per axis of one brick of the mesher's occupancy (the field is made only
    /// in bricks some particle is near, and voxels are classified only in bricks beside those).
    /// Its cube is a whole number of workgroups (asserted where the mesher is built).
    MESHER_BRICK: u32 [u32] = 8;
    /// A brick's occupancy flag: a particle is near one of its samples this frame, so its field
    /// is made there.
    BRICK_NEAR: u32 [u32] = 1;
    /// A brick's occupancy flag: a particle was near it last frame, so its samples still hold
    /// last frame's field; they are cleared unless it is near again. Outside bricks near this
    /// frame the field is therefore zero.
    BRICK_WAS_NEAR: u32 [u32] = 2;
    /// Word offset in the mesher's brick arguments (the per-brick passes' indirect dispatch,
    /// one workgroup a listed brick, in words 0..3): the bricks listed this frame.
    BRICK_ARGS_LISTED: usize [u32] = 3;
    /// Counts per unit of the mesher's field as it is summed (2¹⁶; the field is dimensionless, its
    /// iso level about 0.5): each particle's term is rounded to whole counts, so the integer sum
    /// is the same in any order.
    FIELD_COUNTS: f32 [f32] = 65536.0;
    /// Word offset in the mesher's state buffer: generate's indirect dispatch arguments.
    STATE_DISPATCH: u64 [u32] = 0;
    /// Word offset: the indirect draw arguments.
    STATE_DRAW: u64 [u32] = 4;
    /// Word offset: triangles before clamping.
    STATE_TRIANGLES: usize [u32] = 8;
    /// Word offset: active voxels.
    STATE_ACTIVE: usize [u32] = 9;
    /// Word offset: the window origin (f32 bits).
    STATE_ORIGIN: usize [u32] = 12;
    /// Word offset: the bounds (ordered u32s).
    STATE_BOUNDS: usize [u32] = 16;
    /// Fog mode of the snow view uniform: none.
    FOG_OFF: u32 [u32] = 0;
    /// Fog mode: linear.
    FOG_LINEAR: u32 [u32] = 1;
    /// Fog mode: exponential.
    FOG_EXPONENTIAL: u32 [u32] = 2;
    /// Fog mode: exponential squared.
    FOG_EXPONENTIAL_SQUARED: u32 [u32] = 3;
    /// Fog mode: atmospheric.
    FOG_ATMOSPHERIC: u32 [u32] = 4;
    /// A particle tag's low bits that hold its zone's number; the release second is above them.
    TAG_ZONE_BITS: u32 [u32] = 16;
    /// Release zones whose removals are counted one by one (numbers 1 to 1,023; later numbers
    /// count together under 0, with unnumbered particles).
    ZONE_COUNTED: u32 [u32] = 1024;
    /// Cause of a removal, as its counter's place: off the terrain (its extent or a hole).
    REMOVAL_OUTSIDE: u32 [u32] = 0;
    /// Removal cause: a NaN or infinite state.
    REMOVAL_NON_FINITE: u32 [u32] = 1;
    /// Removal cause: baked into the deposit.
    REMOVAL_BAKED: u32 [u32] = 2;
    /// Sprite colours of the snow view uniform: all the sprite colour.
    SPRITES_PLAIN: u32 [u32] = 0;
    /// Sprite colours: by speed.
    SPRITES_BY_SPEED: u32 [u32] = 1;
    /// Sprite colours: by release zone.
    SPRITES_BY_ZONE: u32 [u32] = 2;
    /// Sprite colours: by age since release.
    SPRITES_BY_AGE: u32 [u32] = 3;
}

/// The shared constants as a shader library, `#import bevy_avalanche::constants::NAME`, for the
/// shaders Bevy composes (the draws, and users' own); the kernels get [`SHARED_WGSL`] prepended.
pub const CONSTANTS_SHADER: bevy::asset::Handle<bevy::shader::Shader> = bevy::asset::uuid_handle!("5f0c3a52-7d1e-4b8a-9a41-2c6e8f1d0b37");

/// Adds [`CONSTANTS_SHADER`] to the app's shaders (once; later calls change nothing).
pub fn load_library(app: &mut bevy::app::App) {
    let Some(mut shaders) = app.world_mut().get_resource_mut::<bevy::asset::Assets<bevy::shader::Shader>>() else { return };
    if !shaders.contains(&CONSTANTS_SHADER) {
        let source = format!("#define_import_path bevy_avalanche::constants\n{SHARED_WGSL}");
        let shader = bevy::shader::Shader::from_wgsl(source, concat!(file!(), "/SHARED_WGSL"));
        if let Err(e) = shaders.insert(&CONSTANTS_SHADER, shader) {
            bevy::log::error!("bevy_avalanche: the constants shader library was not added: {e}");
        }
    }
}
