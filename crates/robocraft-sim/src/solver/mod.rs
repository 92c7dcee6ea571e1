//! The MLS-MPM solver: particles, a background grid, one substep at a time.
//!
//! Transfer is APIC with quadratic B-spline weights (Hu et al., "A moving least squares material
//! point method", 2018), the constitutive model is fixed-corotated elasticity with a von Mises
//! return mapping on the Hencky strain, as PlasticineLab's `mpm_simulator.py`.
//!
//! Parallel and deterministic: particles are binned into 2×2-cell columns of the grid; columns
//! of one of four colours never touch the same node, so they scatter in parallel without atomics,
//! and each node sums its contributions in the same order (colour by colour, particle index
//! order within a column) whatever the number of threads. Only the nodes the particles can reach
//! are cleared and updated.

use rayon::prelude::*;
pub use robocraft_geom::ColliderShape;

use crate::lanes::LANES;
use crate::params::MpmParams;
use crate::svd::{identity, Mat3};

mod kernels;
use kernels::*;

/// Width, in cells, of a scatter column along x and y. Two is the smallest width for which
/// same-coloured columns (four apart) write disjoint nodes.
const TILE: usize = 2;

/// The regular background grid: `cells` nodes per axis from `lower` with spacing `dx`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridSpec {
    /// World position of node (0, 0, 0), m.
    pub lower: [f32; 3],
    /// Node spacing, m.
    pub dx: f32,
    /// Nodes per axis.
    pub cells: usize,
    /// Nodes next to each wall whose outward velocity is removed (PlasticineLab: 3). Along z
    /// the low side is the table: node `boundary` lies on it.
    pub boundary: usize,
}

impl GridSpec {
    /// World position of a node.
    #[inline(always)]
    pub fn node_position(&self, i: usize, j: usize, k: usize) -> [f32; 3] {
        [
            self.lower[0] + i as f32 * self.dx,
            self.lower[1] + j as f32 * self.dx,
            self.lower[2] + k as f32 * self.dx,
        ]
    }

    /// The box particles are kept in, m: the nodes of the outermost cells are never a
    /// particle's stencil centre.
    pub fn particle_bounds(&self) -> ([f32; 3], [f32; 3]) {
        let lo = self.dx * 1.0;
        let hi = self.dx * (self.cells as f32 - 2.0);
        (
            [self.lower[0] + lo, self.lower[1] + lo, self.lower[2] + lo],
            [self.lower[0] + hi, self.lower[1] + hi, self.lower[2] + hi],
        )
    }
}

/// How the table (the plane z = 0) acts on material below it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TableContact {
    /// Material touching the table does not move (the object is held in place).
    Sticky,
    /// Coulomb friction with this coefficient; material may lift off.
    Friction(f32),
}

/// A box, m, outside which [`collide`] leaves a node's velocity alone: the shape's bounds grown
/// by the distance where the soft layer's weight `exp(−softness·s)` falls to 0.1, and a margin
/// for rounding.
fn reach(shape: &ColliderShape, softness: f32) -> ([f32; 3], [f32; 3]) {
    let layer = if softness > 0.0 {
        std::f32::consts::LN_10 / softness
    } else {
        0.0
    };
    shape.bounds(layer * 1.01 + 1e-5)
}

/// A rigid tool acting on grid nodes during one substep.
#[derive(Clone, Copy, Debug)]
pub struct Collider {
    /// Where it is at the start of the substep.
    pub shape: ColliderShape,
    /// Its velocity during the substep, m/s.
    pub velocity: [f32; 3],
    /// Coulomb friction coefficient against the material.
    pub friction: f32,
}

/// One material point.
#[derive(Clone, Copy, Debug)]
#[repr(C)]
pub struct Particle {
    /// Position, m.
    pub x: [f32; 3],
    /// Velocity, m/s.
    pub v: [f32; 3],
    /// APIC affine velocity field, 1/s.
    pub c: Mat3,
    /// Deformation gradient (elastic part after plastic return mapping).
    pub f: Mat3,
}

impl Particle {
    /// A particle at rest, undeformed.
    pub fn at_rest(x: [f32; 3]) -> Particle {
        Particle {
            x,
            v: [0.0; 3],
            c: [[0.0; 3]; 3],
            f: identity(),
        }
    }
}

/// Constants of one substep, derived once.
#[derive(Clone, Copy, Debug)]
struct StepConstants {
    dt: f32,
    inv_dx: f32,
    dx: f32,
    mu: f32,
    lambda: f32,
    yield_strain: f32,
    min_sigma: f32,
    particle_mass: f32,
    stress_scale: f32,
    gravity: [f32; 3],
    softness: f32,
}

/// Raw pointer that may cross threads; every use writes memory no other thread touches.
#[derive(Clone, Copy)]
struct SyncPtr<T>(*mut T);
unsafe impl<T> Send for SyncPtr<T> {}
unsafe impl<T> Sync for SyncPtr<T> {}

impl<T> SyncPtr<T> {
    #[inline(always)]
    fn get(self) -> *mut T {
        self.0
    }
}

/// Node bounds touched in a substep, inclusive-exclusive per axis.
#[derive(Clone, Copy, Debug, PartialEq)]
struct NodeBox {
    lo: [usize; 3],
    hi: [usize; 3],
}

impl NodeBox {
    const EMPTY: NodeBox = NodeBox {
        lo: [0; 3],
        hi: [0; 3],
    };
}

/// Particles, grid and scratch memory of an MLS-MPM simulation.
#[derive(Clone)]
pub struct Mpm {
    params: MpmParams,
    grid_spec: GridSpec,
    particle_volume: f32,
    particle_mass: f32,
    particles: Vec<Particle>,
    /// Per node: momentum (then velocity) and mass. z is the fastest axis.
    grid: Vec<[f32; 4]>,
    touched: NodeBox,
    base: Vec<[i32; 3]>,
    tile_of: Vec<u32>,
    order: Vec<u32>,
    tile_start: Vec<u32>,
    tile_cursor: Vec<u32>,
    colour_tiles: [Vec<u32>; 4],
    substeps: u64,
    /// Run the particle-to-grid lanes on AVX2 (detected once; same results either way).
    wide_lanes: bool,
}

impl Mpm {
    /// A simulation of `positions`, each particle of volume `particle_volume` (m³).
    pub fn new(
        params: MpmParams,
        grid_spec: GridSpec,
        positions: &[[f32; 3]],
        particle_volume: f32,
    ) -> Mpm {
        let n = grid_spec.cells;
        let tiles_per_axis = n.div_ceil(TILE);
        let particle_mass = params.density * particle_volume;
        Mpm {
            params,
            grid_spec,
            particle_volume,
            particle_mass,
            particles: positions.iter().map(|&x| Particle::at_rest(x)).collect(),
            grid: vec![[0.0; 4]; n * n * n],
            touched: NodeBox::EMPTY,
            base: vec![[0; 3]; positions.len()],
            tile_of: vec![0; positions.len()],
            order: vec![0; positions.len()],
            tile_start: vec![0; tiles_per_axis * tiles_per_axis + 1],
            tile_cursor: vec![0; tiles_per_axis * tiles_per_axis],
            colour_tiles: Default::default(),
            substeps: 0,
            wide_lanes: has_wide_lanes(),
        }
    }

    /// The particles.
    pub fn particles(&self) -> &[Particle] {
        &self.particles
    }

    /// Mutable access, for setting initial velocities in tests and scenes.
    pub fn particles_mut(&mut self) -> &mut [Particle] {
        &mut self.particles
    }

    /// Particle positions, m.
    pub fn positions(&self) -> Vec<[f32; 3]> {
        self.particles.iter().map(|p| p.x).collect()
    }

    /// Mass of one particle, kg.
    pub fn particle_mass(&self) -> f32 {
        self.particle_mass
    }

    /// Volume of one particle at rest, m³.
    pub fn particle_volume(&self) -> f32 {
        self.particle_volume
    }

    /// The grid.
    pub fn grid_spec(&self) -> &GridSpec {
        &self.grid_spec
    }

    /// The material and solver constants.
    pub fn params(&self) -> &MpmParams {
        &self.params
    }

    /// Substeps run so far.
    pub fn substeps(&self) -> u64 {
        self.substeps
    }

    /// Total mass on the grid after the last substep's transfer, kg (equals the particles'
    /// total mass up to rounding: the B-spline weights sum to one).
    pub fn grid_mass(&self) -> f64 {
        let n = self.grid_spec.cells;
        let b = self.touched;
        let mut sum = 0.0f64;
        for i in b.lo[0]..b.hi[0] {
            for j in b.lo[1]..b.hi[1] {
                for k in b.lo[2]..b.hi[2] {
                    sum += self.grid[(i * n + j) * n + k][3] as f64;
                }
            }
        }
        sum
    }

    /// Total momentum of the particles, kg·m/s.
    pub fn momentum(&self) -> [f64; 3] {
        let mut p = [0.0f64; 3];
        for q in &self.particles {
            for (a, v) in p.iter_mut().zip(q.v) {
                *a += v as f64;
            }
        }
        p.map(|a| a * self.particle_mass as f64)
    }

    fn constants(&self) -> StepConstants {
        let dx = self.grid_spec.dx;
        let inv_dx = 1.0 / dx;
        StepConstants {
            dt: self.params.dt,
            inv_dx,
            dx,
            mu: self.params.mu(),
            lambda: self.params.lambda(),
            yield_strain: self.params.yield_stress / (2.0 * self.params.mu()),
            min_sigma: self.params.min_singular_value,
            particle_mass: self.particle_mass,
            stress_scale: -self.params.dt * self.particle_volume * 4.0 * inv_dx * inv_dx,
            gravity: self.params.gravity,
            softness: self.params.collider_softness,
        }
    }

    /// Advances one substep of `params.dt` with `colliders` acting on the grid.
    pub fn substep(&mut self, colliders: &[Collider], table: TableContact) {
        let k = self.constants();
        // The eight parallel phases run from inside the pool: called from a thread outside
        // it, each would hand its work over and put the caller to sleep until it is done.
        rayon::scope(|_| {
            self.clear_touched();
            self.bin();
            self.particle_to_grid(&k);
            self.update_grid(&k, colliders, table);
            self.grid_to_particle(&k);
        });
        self.substeps += 1;
    }

    fn clear_touched(&mut self) {
        let n = self.grid_spec.cells;
        let b = self.touched;
        if b.hi[0] <= b.lo[0] {
            return;
        }
        let plane = n * n;
        self.grid[b.lo[0] * plane..b.hi[0] * plane]
            .par_chunks_mut(plane)
            .for_each(|slab| {
                for j in b.lo[1]..b.hi[1] {
                    slab[j * n + b.lo[2]..j * n + b.hi[2]].fill([0.0; 4]);
                }
            });
    }

    /// Stencil base cells, the touched node box, and a stable counting sort of the particles
    /// by scatter column.
    fn bin(&mut self) {
        let spec = self.grid_spec;
        let inv_dx = 1.0 / spec.dx;
        let tiles_per_axis = spec.cells.div_ceil(TILE);
        let (lo, hi) = self
            .particles
            .par_iter()
            .zip(self.base.par_iter_mut())
            .zip(self.tile_of.par_iter_mut())
            .with_min_len(1024)
            .fold(
                || ([i32::MAX; 3], [i32::MIN; 3]),
                |(mut lo, mut hi), ((p, base), tile)| {
                    let mut b = [0i32; 3];
                    for a in 0..3 {
                        // Particles stay at least one cell inside the grid, so the value is
                        // positive and truncation is the floor (without a libm call).
                        b[a] = ((p.x[a] - spec.lower[a]) * inv_dx - 0.5) as i32;
                        lo[a] = lo[a].min(b[a]);
                        hi[a] = hi[a].max(b[a]);
                    }
                    *base = b;
                    *tile = (b[0] as usize / TILE * tiles_per_axis + b[1] as usize / TILE) as u32;
                    (lo, hi)
                },
            )
            .reduce(
                || ([i32::MAX; 3], [i32::MIN; 3]),
                |(l0, h0), (l1, h1)| {
                    (
                        [0, 1, 2].map(|a| l0[a].min(l1[a])),
                        [0, 1, 2].map(|a| h0[a].max(h1[a])),
                    )
                },
            );
        self.touched = if self.particles.is_empty() {
            NodeBox::EMPTY
        } else {
            NodeBox {
                lo: lo.map(|v| v as usize),
                hi: hi.map(|v| v as usize + 3),
            }
        };
        let starts = &mut self.tile_start;
        starts.fill(0);
        for &t in &self.tile_of {
            starts[t as usize + 1] += 1;
        }
        for c in &mut self.colour_tiles {
            c.clear();
        }
        for t in 0..starts.len() - 1 {
            if starts[t + 1] > 0 {
                let (tx, ty) = (t / tiles_per_axis, t % tiles_per_axis);
                self.colour_tiles[(tx % 2) * 2 + ty % 2].push(t as u32);
            }
            starts[t + 1] += starts[t];
        }
        let cursor = &mut self.tile_cursor;
        cursor.copy_from_slice(&starts[..starts.len() - 1]);
        for (i, &t) in self.tile_of.iter().enumerate() {
            let c = &mut cursor[t as usize];
            self.order[*c as usize] = i as u32;
            *c += 1;
        }
    }

    fn particle_to_grid(&mut self, k: &StepConstants) {
        let n = self.grid_spec.cells;
        let lower = self.grid_spec.lower;
        let grid = SyncPtr(self.grid.as_mut_ptr());
        let particles = SyncPtr(self.particles.as_mut_ptr());
        let base = &self.base;
        let order = &self.order;
        let starts = &self.tile_start;
        let wide = self.wide_lanes;
        for tiles in &self.colour_tiles {
            tiles.par_iter().for_each(|&t| {
                let range = starts[t as usize] as usize..starts[t as usize + 1] as usize;
                // SAFETY: each particle index is in exactly one column, and each column is
                // handled by one task, so no other thread touches these particles; columns
                // of one colour are 2·TILE cells apart and a particle writes the 3×3×3 nodes
                // from its base cell, so they write disjoint nodes, and colours run one after
                // the other.
                with_lanes(
                    wide,
                    #[inline(always)]
                    || {
                        for chunk in order[range].chunks(LANES) {
                            unsafe { scatter_chunk(chunk, particles, base, lower, n, grid, k) };
                        }
                    },
                );
            });
        }
    }

    fn update_grid(&mut self, k: &StepConstants, colliders: &[Collider], table: TableContact) {
        let spec = self.grid_spec;
        let n = spec.cells;
        let b = self.touched;
        if b.hi[0] <= b.lo[0] {
            return;
        }
        let plane = n * n;
        let bound = spec.boundary;
        let reach: Vec<([f32; 3], [f32; 3])> = colliders
            .iter()
            .map(|c| reach(&c.shape, k.softness))
            .collect();
        self.grid[b.lo[0] * plane..b.hi[0] * plane]
            .par_chunks_mut(plane)
            .enumerate()
            .for_each(|(di, slab)| {
                let i = b.lo[0] + di;
                for j in b.lo[1]..b.hi[1] {
                    for kk in b.lo[2]..b.hi[2] {
                        let node = &mut slab[j * n + kk];
                        let m = node[3];
                        if m <= 0.0 {
                            continue;
                        }
                        let inv_m = 1.0 / m;
                        let mut v = [
                            node[0] * inv_m + k.dt * k.gravity[0],
                            node[1] * inv_m + k.dt * k.gravity[1],
                            node[2] * inv_m + k.dt * k.gravity[2],
                        ];
                        if !colliders.is_empty() {
                            let x = spec.node_position(i, j, kk);
                            for (c, (lo, hi)) in colliders.iter().zip(&reach) {
                                let near = (0..3).all(|a| x[a] >= lo[a] && x[a] <= hi[a]);
                                if near {
                                    v = collide(c, &x, v, k.softness);
                                }
                            }
                        }
                        let idx = [i, j, kk];
                        for a in 0..2 {
                            if idx[a] < bound && v[a] < 0.0 || idx[a] + bound > n && v[a] > 0.0 {
                                v[a] = 0.0;
                            }
                        }
                        // The nodes on the table plane too: left free, they carry 3/4 of a
                        // resting particle's weight, and a pinch pressed material 1.4 mm into
                        // the table.
                        if kk <= bound {
                            match table {
                                TableContact::Sticky => v = [0.0; 3],
                                TableContact::Friction(mu) => {
                                    if v[2] < 0.0 {
                                        let vt = (v[0] * v[0] + v[1] * v[1]).sqrt();
                                        let scale = if vt > 0.0 {
                                            (1.0 + mu * v[2] / vt).max(0.0)
                                        } else {
                                            0.0
                                        };
                                        v = [v[0] * scale, v[1] * scale, 0.0];
                                    }
                                }
                            }
                        }
                        if kk + bound > n && v[2] > 0.0 {
                            v[2] = 0.0;
                        }
                        node[0] = v[0];
                        node[1] = v[1];
                        node[2] = v[2];
                    }
                }
            });
    }

    fn grid_to_particle(&mut self, k: &StepConstants) {
        let spec = self.grid_spec;
        let grid = &self.grid;
        let wide = self.wide_lanes;
        self.particles
            .par_chunks_mut(G2P_CHUNK)
            .zip(self.base.par_chunks(G2P_CHUNK))
            .for_each(|(ps, bs)| {
                with_lanes(
                    wide,
                    #[inline(always)]
                    || {
                        for (p, b) in ps.iter_mut().zip(bs) {
                            gather_particle(p, b, grid, &spec, k);
                        }
                    },
                )
            });
    }

    /// Whether every particle is more than `clearance` (m) outside each of `shapes`.
    pub fn clear_of(&self, shapes: &[ColliderShape], clearance: f32) -> bool {
        let near: Vec<_> = shapes
            .iter()
            .map(|s| (s, s.bounds(clearance * 1.01 + 1e-6)))
            .collect();
        self.particles.par_iter().with_min_len(1024).all(|p| {
            near.iter().all(|(s, (lo, hi))| {
                let inside = (0..3).all(|a| p.x[a] >= lo[a] && p.x[a] <= hi[a]);
                !inside || s.distance(&p.x) > clearance
            })
        })
    }

    /// Whether every particle's state is finite; the first offender otherwise.
    pub fn check_finite(&self) -> Option<String> {
        self.particles.iter().enumerate().find_map(|(i, p)| {
            let ok =
                p.x.iter()
                    .chain(&p.v)
                    .chain(p.f.iter().flatten())
                    .all(|v| v.is_finite());
            (!ok).then(|| format!("particle {i} has position {:?}, velocity {:?}", p.x, p.v))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use robocraft_geom::{Capsule, Cylinder};

    /// A 2 cm block of 4,096 particles with random velocities and affine fields, squeezed by a
    /// capsule and a cylinder moving into it.
    fn squeezed_block() -> (Mpm, [Collider; 2]) {
        let spec = GridSpec {
            lower: [-0.05, -0.05, -3.0 * 0.1 / 32.0],
            dx: 0.1 / 32.0,
            cells: 32,
            boundary: 3,
        };
        let mut positions = Vec::new();
        for i in 0..16 {
            for j in 0..16 {
                for k in 0..16 {
                    let at = |v: usize| -0.01 + (v as f32 + 0.5) * 0.02 / 16.0;
                    positions.push([at(i), at(j), at(k) + 0.011]);
                }
            }
        }
        let mut mpm = Mpm::new(
            MpmParams::default(),
            spec,
            &positions,
            (0.02f32 / 16.0).powi(3),
        );
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        for p in mpm.particles_mut() {
            p.v = [0, 1, 2].map(|_| rng.random_range(-0.05..0.05));
            for row in p.c.iter_mut() {
                for x in row.iter_mut() {
                    *x = rng.random_range(-5.0..5.0);
                }
            }
        }
        let capsule = ColliderShape::Capsule(Capsule {
            a: [-0.012, 0.0, 0.004].into(),
            b: [-0.012, 0.0, 0.04].into(),
            radius: 0.004,
        });
        let cylinder = ColliderShape::Cylinder(Cylinder {
            a: [0.012, 0.003, 0.002].into(),
            b: [0.012, 0.003, 0.04].into(),
            radius: 0.004,
        });
        let colliders = [
            Collider {
                shape: capsule,
                velocity: [0.25, 0.0, 0.0],
                friction: 0.5,
            },
            Collider {
                shape: cylinder,
                velocity: [-0.25, 0.0, -0.05],
                friction: 0.5,
            },
        ];
        (mpm, colliders)
    }

    #[test]
    fn wide_lanes_give_bitwise_the_portable_result() {
        if !has_wide_lanes() {
            eprintln!("no AVX2 and FMA on this CPU: nothing to compare");
            return;
        }
        let (mut wide, colliders) = squeezed_block();
        let mut portable = wide.clone();
        wide.wide_lanes = true;
        portable.wide_lanes = false;
        for _ in 0..30 {
            wide.substep(&colliders, TableContact::Sticky);
            portable.substep(&colliders, TableContact::Sticky);
        }
        let moved = wide
            .particles()
            .iter()
            .filter(|p| p.f != identity())
            .count();
        assert!(moved > 1000, "only {moved} particles deformed");
        for (i, (a, b)) in wide
            .particles()
            .iter()
            .zip(portable.particles())
            .enumerate()
        {
            let bits = |p: &Particle| {
                p.x.iter()
                    .chain(&p.v)
                    .chain(p.c.iter().flatten())
                    .chain(p.f.iter().flatten())
                    .map(|v| v.to_bits())
                    .collect::<Vec<_>>()
            };
            assert_eq!(bits(a), bits(b), "particle {i}");
        }
    }

    #[test]
    fn a_collider_moves_no_node_outside_its_reach() {
        let (_, colliders) = squeezed_block();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        for softness in [2664.0f32, 500.0, 0.0] {
            let mut inside_layer = 0;
            for c in &colliders {
                let (lo, hi) = reach(&c.shape, softness);
                for _ in 0..200_000 {
                    let x = [0, 1, 2].map(|a| rng.random_range(lo[a] - 0.004..hi[a] + 0.004));
                    let v = [0.1, -0.2, 0.3];
                    let out = collide(c, &x, v, softness);
                    let within = (0..3).all(|a| x[a] >= lo[a] && x[a] <= hi[a]);
                    if out != v {
                        inside_layer += 1;
                        assert!(within, "{x:?} was moved but lies outside {lo:?}..{hi:?}");
                    }
                }
            }
            assert!(inside_layer > 1000, "softness {softness}: {inside_layer}");
        }
    }
}
