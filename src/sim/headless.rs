//! A simulation without an app: either path set up, fed and stepped the same way, for tools,
//! tests, the benchmark and the scenario runner (which would otherwise each repeat the GPU's
//! buffer upkeep).

use super::bodies::scene::BodyScene;
use super::cpu::CpuSim;
use super::gpu::kernels::Kernels;
use super::gpu::{GpuSim, GpuSimError, TAG_BYTES};
use super::grid::SimGrid;
use super::layout::{Blast, CONTACT_GRANULAR, COUNTERS_BYTES, Particle, ParticleHistory, SimUniform, StepCounters, ZONE_COUNTED, ZoneRemovals};
use crate::compute::{GpuReadError, headless_device, read_buffer_blocking};
use crate::terrain::TerrainPlanes;

/// Why a GPU simulation could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum HeadlessError {
    /// No adapter or device (the CPU path still works).
    #[error("no GPU device: {0}")]
    Device(String),
    /// The capacity, grid or terrain do not fit the device.
    #[error(transparent)]
    Sim(#[from] GpuSimError),
}

enum Engine {
    Cpu(Box<CpuSim>),
    Gpu { sim: Box<GpuSim>, device: wgpu::Device, queue: wgpu::Queue },
}

/// What a headless simulation's next substeps depend on besides its constants, terrain,
/// resistance and bodies: what a checkpoint keeps. Restored into a simulation set up the same
/// way, the CPU path continues bit for bit as if never stopped.
#[derive(Clone, Debug, PartialEq)]
pub struct SimState {
    /// Every slot in use, in the simulation's (grid) order.
    pub particles: Vec<Particle>,
    /// The granular law's history per slot, in the same order (empty with the paper's law).
    pub history: Vec<ParticleHistory>,
    /// Each slot's tag, in the same order.
    pub tags: Vec<u32>,
    /// The removal counters so far.
    pub counters: StepCounters,
    /// The removals of each zone's particles so far, by place ([`super::layout::zone_place`];
    /// empty: none, as from a state taken before zones were counted).
    pub zone_removals: Vec<ZoneRemovals>,
    /// The tag the next added particle gets.
    pub next_tag: u32,
}

/// Particles on a terrain, simulated on the CPU oracle or a GPU device of its own.
///
/// Invariant: `slots` particles have been added (at most the capacity); the uniform's
/// `num_particles` is kept equal to it.
pub struct HeadlessSim<'a> {
    engine: Engine,
    planes: &'a TerrainPlanes,
    uniform: SimUniform,
    slots: u32,
    /// The tag the next added particle gets: particles are tagged 0, 1, 2, … in the order they
    /// were added, and keep their tag through every reorder ([`HeadlessSim::tags`]).
    next_tag: u32,
}

impl<'a> HeadlessSim<'a> {
    /// The CPU oracle, for `capacity` particles.
    pub fn cpu(grid: SimGrid, capacity: u32, planes: &'a TerrainPlanes, uniform: SimUniform) -> Self {
        Self { engine: Engine::Cpu(Box::new(CpuSim::new(grid, capacity))), planes, uniform, slots: 0, next_tag: 0 }
    }

    /// The GPU pipeline on a device of its own ([`headless_device`]).
    pub fn gpu(grid: SimGrid, capacity: u32, planes: &'a TerrainPlanes, uniform: SimUniform) -> Result<Self, HeadlessError> {
        let (device, queue, _) = headless_device().map_err(HeadlessError::Device)?;
        Self::gpu_on(device, queue, grid, capacity, planes, uniform)
    }

    /// The GPU pipeline on a given device.
    pub fn gpu_on(
        device: wgpu::Device,
        queue: wgpu::Queue,
        grid: SimGrid,
        capacity: u32,
        planes: &'a TerrainPlanes,
        uniform: SimUniform,
    ) -> Result<Self, HeadlessError> {
        Self::gpu_with(device, queue, None, grid, capacity, planes, uniform)
    }

    /// [`HeadlessSim::gpu_on`] with pipelines compiled before (`Kernels::new` or
    /// `Kernels::with_staging` on the same device), or compiled here for `None`.
    pub fn gpu_with(
        device: wgpu::Device,
        queue: wgpu::Queue,
        kernels: Option<&Kernels>,
        grid: SimGrid,
        capacity: u32,
        planes: &'a TerrainPlanes,
        uniform: SimUniform,
    ) -> Result<Self, HeadlessError> {
        let mut sim = match kernels {
            Some(kernels) => GpuSim::with_kernels(&device, kernels, grid, capacity)?,
            None => GpuSim::new(&device, grid, capacity)?,
        };
        sim.upload_terrain(&device, planes)?;
        sim.reset_counters(&queue);
        let mut out = Self { engine: Engine::Gpu { sim: Box::new(sim), device, queue }, planes, uniform, slots: 0, next_tag: 0 };
        out.set_uniform(uniform)?;
        Ok(out)
    }

    /// Adds particles after the ones there, tagged in order from the next tag; returns how many
    /// fitted.
    pub fn add(&mut self, particles: &[Particle]) -> usize {
        let tags: Vec<u32> = (0..particles.len() as u32).map(|k| self.next_tag + k).collect();
        let taken = self.add_tagged(particles, &tags);
        self.next_tag += taken as u32;
        taken
    }

    /// Adds particles after the ones there with the given tags (as an app tags them: the zone's
    /// number and the release second, [`super::tags::ParticleTag`]); returns how many fitted
    /// (at most one per tag).
    pub fn add_tagged(&mut self, particles: &[Particle], tags: &[u32]) -> usize {
        let particles = &particles[..particles.len().min(tags.len())];
        let taken = match &mut self.engine {
            Engine::Cpu(cpu) => cpu.append_tagged(particles, tags),
            Engine::Gpu { sim, queue, .. } => {
                let taken = particles.len().min((sim.capacity - self.slots) as usize);
                sim.write_particles(queue, self.slots, &particles[..taken]);
                sim.write_tags(queue, self.slots, &tags[..taken]);
                taken
            }
        };
        self.slots += taken as u32;
        // The same law as before, so its history (if any) is in place: this cannot fail.
        self.set_uniform(self.uniform).ok();
        taken
    }

    /// Replaces the constants of the next substeps (coefficients, Δt, gravity); `Err`, and the
    /// previous constants kept, if the GPU cannot hold the granular law's history.
    pub fn set_uniform(&mut self, uniform: SimUniform) -> Result<(), HeadlessError> {
        let uniform = SimUniform { num_particles: self.slots, ..uniform };
        if let Engine::Gpu { sim, device, queue } = &mut self.engine {
            sim.write_uniform(device, queue, &uniform, self.slots)?;
        }
        self.uniform = uniform;
        Ok(())
    }

    /// Replaces the rigid bodies the particles collide with (bodies that stand still when the
    /// scene has no velocities: walls, gates, obstacles).
    pub fn set_bodies(&mut self, scene: std::sync::Arc<BodyScene>) -> Result<(), HeadlessError> {
        match &mut self.engine {
            Engine::Cpu(cpu) => cpu.bodies = scene,
            Engine::Gpu { sim, device, queue } => sim.upload_bodies(device, queue, &scene)?,
        }
        Ok(())
    }

    /// Lays resistance areas: a drag coefficient c_res per terrain cell (row-major, the terrain's
    /// cells; see `cpu::resistance_at`) that the depth-averaged laws add as c_res·u²/h; `Err` if
    /// the length is not the terrain's cell count.
    pub fn set_resistance(&mut self, coefficients: &[f32]) -> Result<(), String> {
        let cells = self.planes.cells.x as usize * self.planes.cells.y as usize;
        if coefficients.len() != cells {
            return Err(format!("{} resistance coefficients for {cells} terrain cells", coefficients.len()));
        }
        match &mut self.engine {
            Engine::Cpu(cpu) => cpu.resistance = if coefficients.iter().any(|&c| c > 0.0) { coefficients.to_vec() } else { Vec::new() },
            Engine::Gpu { sim, queue, .. } => sim.write_resistance(queue, coefficients),
        }
        // The next substeps read them.
        self.set_uniform(self.uniform).ok();
        Ok(())
    }

    /// Applies blasts to the particles added so far (before the next substeps).
    pub fn blast(&mut self, blasts: &[Blast]) {
        match &mut self.engine {
            Engine::Cpu(cpu) => cpu.apply_blasts(blasts),
            Engine::Gpu { sim, device, queue } => {
                let mut encoder = device.create_command_encoder(&Default::default());
                sim.encode_blasts(device, &mut encoder, blasts);
                queue.submit([encoder.finish()]);
            }
        }
    }

    /// The constants in force.
    pub fn uniform(&self) -> &SimUniform {
        &self.uniform
    }

    /// Runs `substeps` substeps (submitted at once on the GPU; [`HeadlessSim::particles`] waits).
    pub fn step(&mut self, substeps: u32) {
        match &mut self.engine {
            Engine::Cpu(cpu) => (0..substeps).for_each(|_| cpu.step(&self.uniform, self.planes)),
            Engine::Gpu { sim, device, queue } => {
                let mut encoder = device.create_command_encoder(&Default::default());
                sim.encode_substeps(&mut encoder, substeps);
                queue.submit([encoder.finish()]);
            }
        }
    }

    /// The bake pass (after substeps): particles at rest for the uniform's `bake_time` join the
    /// deposit and are removed.
    pub fn bake(&mut self) {
        match &mut self.engine {
            Engine::Cpu(cpu) => {
                cpu.bake(&self.uniform, self.planes);
            }
            Engine::Gpu { sim, device, queue } => {
                let mut encoder = device.create_command_encoder(&Default::default());
                sim.encode_bake(&mut encoder, &self.uniform);
                queue.submit([encoder.finish()]);
            }
        }
        // The next substeps read the deposit (the same law as before: this cannot fail).
        self.set_uniform(self.uniform).ok();
    }

    /// Gives up the slots past the last live particle, so the next [`HeadlessSim::add`] takes
    /// them (as an app's releases do; run a substep after removals first, whose sort puts the
    /// removed particles last). Waits for the GPU; `Err`, and nothing given up, if it cannot be
    /// read.
    pub fn recycle(&mut self) -> Result<(), GpuReadError> {
        let kept = self.particles()?.iter().rposition(Particle::is_alive).map_or(0, |i| i + 1) as u32;
        if let Engine::Cpu(cpu) = &mut self.engine {
            cpu.trim_removed();
        }
        self.slots = kept;
        // The same law as before: this cannot fail.
        self.set_uniform(self.uniform).ok();
        Ok(())
    }

    /// The deposit's counts per height sample (see [`super::deposit::SnowDeposit`]).
    pub fn deposit(&self) -> Result<Vec<u32>, GpuReadError> {
        let samples = self.planes.heights.len();
        Ok(match &self.engine {
            Engine::Cpu(cpu) if cpu.deposit.lies_on(self.planes) => cpu.deposit.counts().to_vec(),
            Engine::Cpu(_) => vec![0; samples],
            Engine::Gpu { sim, device, queue } => bytemuck::pod_collect_to_vec(&read_buffer_blocking(device, queue, &sim.deposit, samples as u64 * 4)?),
        })
    }

    /// The whole state after the last substep (waits for the GPU; `Err` if it cannot be read).
    pub fn state(&self) -> Result<SimState, GpuReadError> {
        let history = match &self.engine {
            _ if self.uniform.contact_model != CONTACT_GRANULAR => Vec::new(),
            Engine::Cpu(cpu) => cpu.history.clone(),
            Engine::Gpu { sim, device, queue } => {
                let mut history = sim.read_history(device, queue, self.slots)?;
                // The step leaves an empty entry's ξ as it was: zeroed, the state reads as the CPU
                // path's.
                history.iter_mut().flat_map(|h| &mut h.contacts).filter(|e| e.partner == 0).for_each(|e| e.xi = [0.0; 3]);
                history
            }
        };
        Ok(SimState {
            particles: self.particles()?,
            history,
            tags: self.tags()?,
            counters: self.counters()?,
            zone_removals: self.zone_removals()?,
            next_tag: self.next_tag,
        })
    }

    /// Replaces everything added so far with `state` (taken from a simulation set up with the
    /// same grid, capacity, terrain and constants); `Err`, and nothing replaced, when it does not
    /// fit the capacity or its parts disagree in length.
    pub fn restore(&mut self, state: &SimState) -> Result<(), String> {
        let n = state.particles.len();
        let history_fits = state.history.len() == n || (state.history.is_empty() && self.uniform.contact_model != CONTACT_GRANULAR);
        if state.tags.len() != n || !history_fits {
            return Err(format!("{n} particles with {} history entries and {} tags", state.history.len(), state.tags.len()));
        }
        match &mut self.engine {
            Engine::Cpu(cpu) => {
                cpu.restore(self.uniform.contact_model, &state.particles, &state.history, &state.tags, state.counters)?;
                cpu.set_zone_removals(&state.zone_removals);
            }
            Engine::Gpu { sim, device, queue } => {
                if n > sim.capacity as usize {
                    return Err(format!("{n} particles for {} slots", sim.capacity));
                }
                // The law's history is allocated (and its contact model set) before it is written.
                sim.write_uniform(device, queue, &SimUniform { num_particles: n as u32, ..self.uniform }, n as u32).map_err(|e| e.to_string())?;
                sim.write_particles(queue, 0, &state.particles);
                sim.write_tags(queue, 0, &state.tags);
                sim.write_history(queue, &state.history);
                sim.write_counters(queue, &state.counters, &state.zone_removals);
            }
        }
        self.slots = n as u32;
        self.next_tag = state.next_tag;
        self.set_uniform(self.uniform).map_err(|e| e.to_string())
    }

    /// The particles after the last substep, in the simulation's (grid) order (waits for the
    /// GPU; `Err` if the device is lost).
    pub fn particles(&self) -> Result<Vec<Particle>, GpuReadError> {
        Ok(match &self.engine {
            Engine::Cpu(cpu) => cpu.particles.clone(),
            Engine::Gpu { sim, device, queue } => {
                let bytes = self.slots as u64 * std::mem::size_of::<Particle>() as u64;
                bytemuck::pod_collect_to_vec(&read_buffer_blocking(device, queue, &sim.particles, bytes)?)
            }
        })
    }

    /// Each slot's tag, in the order of [`HeadlessSim::particles`]: the particle's place in the
    /// order of [`HeadlessSim::add`] calls (0 for the first particle added).
    pub fn tags(&self) -> Result<Vec<u32>, GpuReadError> {
        Ok(match &self.engine {
            Engine::Cpu(cpu) => cpu.tags.clone(),
            Engine::Gpu { sim, device, queue } => {
                bytemuck::pod_collect_to_vec(&read_buffer_blocking(device, queue, sim.tags_buffer(), self.slots as u64 * TAG_BYTES)?)
            }
        })
    }

    /// The removal counters so far.
    pub fn counters(&self) -> Result<StepCounters, GpuReadError> {
        Ok(match &self.engine {
            Engine::Cpu(cpu) => cpu.counters,
            Engine::Gpu { sim, device, queue } => {
                bytemuck::pod_read_unaligned(&read_buffer_blocking(device, queue, &sim.counters, std::mem::size_of::<StepCounters>() as u64)?)
            }
        })
    }

    /// The removals of each zone's particles so far by cause, by place
    /// ([`super::layout::zone_place`] of their tags), [`ZONE_COUNTED`] places.
    pub fn zone_removals(&self) -> Result<Vec<ZoneRemovals>, GpuReadError> {
        Ok(match &self.engine {
            Engine::Cpu(cpu) => {
                let mut all = cpu.zone_removals().to_vec();
                all.resize(ZONE_COUNTED as usize, ZoneRemovals::default());
                all
            }
            Engine::Gpu { sim, device, queue } => {
                let data = read_buffer_blocking(device, queue, &sim.counters, COUNTERS_BYTES)?;
                bytemuck::pod_collect_to_vec(&data[std::mem::size_of::<StepCounters>()..])
            }
        })
    }

    /// Particles added so far (live and removed).
    pub fn slots(&self) -> u32 {
        self.slots
    }

    /// The CPU oracle, on that path.
    pub fn cpu_sim(&mut self) -> Option<&mut CpuSim> {
        match &mut self.engine {
            Engine::Cpu(cpu) => Some(cpu),
            Engine::Gpu { .. } => None,
        }
    }

    /// The CPU oracle itself, on that path.
    pub fn into_cpu_sim(self) -> Option<CpuSim> {
        match self.engine {
            Engine::Cpu(cpu) => Some(*cpu),
            Engine::Gpu { .. } => None,
        }
    }

    /// The GPU pipeline and its device and queue, on that path.
    pub fn gpu_sim(&mut self) -> Option<(&mut GpuSim, &wgpu::Device, &wgpu::Queue)> {
        match &mut self.engine {
            Engine::Cpu(_) => None,
            Engine::Gpu { sim, device, queue } => Some((sim, device, queue)),
        }
    }
}
