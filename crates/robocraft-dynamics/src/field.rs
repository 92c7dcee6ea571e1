//! A grip-level displacement field: each particle's mean motion over a whole grip, as a function
//! of where it sits in the grip's frame and of the grip's gap, fitted from the simulator's
//! tracked particles.
//!
//! It knows nothing of the object's shape beyond each particle's own position, so it is far
//! coarser than the network; it costs microseconds a grip where a rollout costs tens of
//! milliseconds, which is what a planner needs to screen thousands of candidate grips before the
//! network scores the best of them.
//!
//! Coordinates, for a particle `p` (world, m) and a grip at `(x, y)` turned by `rz`: `a` along
//! the closing axis and `b` across it (both m, from the grip centre), `s = |a| − d/2` how far the
//! particle lies beyond a closed finger's inner surface, `w = |b|`, and `h = p.z`, its height
//! above the table. The fingers are alike, so the field is mirrored in `a` and `b`: it stores the
//! motion as `(Δa·sgn a, Δb·sgn b, Δz)`.

use std::path::Path;

use rayon::prelude::*;
use robocraft_data::Dataset;
use robocraft_geom::io::{read_npy, write_atomic, write_npy};
use robocraft_geom::EmdWorkspace;
use serde::{Deserialize, Serialize};

use crate::error::{DynamicsError, Result};

/// The field's file in a model folder (its axes and provenance); the nodes are in
/// [`FIELD_NODES`].
pub const FIELD: &str = "grip_field.json";
/// The field's node sums and weights, `(nodes, 4)`: `Σ c·(Δa·sgn a, Δb·sgn b, Δz)` and `Σ c`.
pub const FIELD_NODES: &str = "grip_field.npy";

const FORMAT: u32 = 1;

/// One axis of the grid: `nodes` nodes from `lo`, `step` apart.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Axis {
    /// The first node, m.
    pub lo: f32,
    /// Spacing of the nodes, m.
    pub step: f32,
    /// Nodes.
    pub nodes: usize,
}

impl Axis {
    /// The lower node of `v`'s cell and `v`'s fraction of the way to the next (values outside
    /// the axis are clamped to its ends).
    fn locate(&self, v: f32) -> (usize, f32) {
        let t = ((v - self.lo) / self.step).clamp(0.0, (self.nodes - 1) as f32);
        let i = (t.floor() as usize).min(self.nodes.saturating_sub(2));
        (i, t - i as f32)
    }
}

/// The grid the field lives on. `Default` covers the shaping behaviour policy's grips on the
/// default block: 5 mm cells, `s` from −3 to 5 cm, `w` to 6 cm, heights to 4 cm, gaps 0.5–6 cm.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FieldGrid {
    /// `s = |a| − d/2`, m.
    pub s: Axis,
    /// `w = |b|`, m.
    pub w: Axis,
    /// Height above the table, m.
    pub h: Axis,
    /// The grip's gap `d`, m.
    pub d: Axis,
}

impl Default for FieldGrid {
    fn default() -> Self {
        FieldGrid {
            s: Axis {
                lo: -0.03,
                step: 0.005,
                nodes: 17,
            },
            w: Axis {
                lo: 0.0,
                step: 0.005,
                nodes: 13,
            },
            h: Axis {
                lo: 0.0,
                step: 0.005,
                nodes: 9,
            },
            d: Axis {
                lo: 0.005,
                step: 0.011,
                nodes: 6,
            },
        }
    }
}

impl FieldGrid {
    fn axes(&self) -> [Axis; 4] {
        [self.s, self.w, self.h, self.d]
    }

    fn nodes(&self) -> usize {
        self.axes().iter().map(|a| a.nodes).product()
    }

    fn validate(&self) -> Result<()> {
        for (name, a) in ["s", "w", "h", "d"].iter().zip(self.axes()) {
            if a.nodes < 2 || !(a.step.is_finite() && a.step > 0.0) || !a.lo.is_finite() {
                return Err(DynamicsError::Config(format!(
                    "grip field axis {name}: {} nodes {} m apart from {} m; at least 2 nodes a \
                     positive distance apart are needed",
                    a.nodes, a.step, a.lo
                )));
            }
        }
        Ok(())
    }

    /// The 16 nodes around a point and their multilinear weights.
    fn corners(&self, coords: [f32; 4]) -> [(usize, f32); 16] {
        let axes = self.axes();
        let cells: [(usize, f32); 4] = std::array::from_fn(|k| axes[k].locate(coords[k]));
        let mut out = [(0usize, 0.0f32); 16];
        for (corner, slot) in out.iter_mut().enumerate() {
            let mut index = 0;
            let mut weight = 1.0;
            for k in 0..4 {
                let up = (corner >> k) & 1;
                index = index * axes[k].nodes + cells[k].0 + up;
                weight *= if up == 1 {
                    cells[k].1
                } else {
                    1.0 - cells[k].1
                };
            }
            *slot = (index, weight);
        }
        out
    }
}

/// Where a world point lies in a grip's frame: the field's coordinates and the signs that
/// unmirror its motion.
struct GripFrame {
    centre: [f32; 2],
    along: [f32; 2],
    half_gap: f32,
    d: f32,
}

impl GripFrame {
    fn new(grip: &[f32; 5]) -> GripFrame {
        let [x, y, _, rz, d] = *grip;
        GripFrame {
            centre: [x, y],
            along: [rz.cos(), rz.sin()],
            half_gap: 0.5 * d,
            d,
        }
    }

    /// `(a, b)` of a world point.
    fn ab(&self, p: &[f32; 3]) -> (f32, f32) {
        let (dx, dy) = (p[0] - self.centre[0], p[1] - self.centre[1]);
        let [c, s] = self.along;
        (dx * c + dy * s, -dx * s + dy * c)
    }

    fn coords(&self, p: &[f32; 3], a: f32, b: f32) -> [f32; 4] {
        [a.abs() - self.half_gap, b.abs(), p[2], self.d]
    }

    /// A mirrored grip-frame motion back in the world.
    fn world(&self, a: f32, b: f32, m: [f32; 3]) -> [f32; 3] {
        let da = if a < 0.0 { -m[0] } else { m[0] };
        let db = if b < 0.0 { -m[1] } else { m[1] };
        let [c, s] = self.along;
        [da * c - db * s, da * s + db * c, m[2]]
    }

    /// A world motion in the mirrored grip frame.
    fn mirrored(&self, a: f32, b: f32, v: [f32; 3]) -> [f32; 3] {
        let [c, s] = self.along;
        let (da, db) = (v[0] * c + v[1] * s, -v[0] * s + v[1] * c);
        [
            if a < 0.0 { -da } else { da },
            if b < 0.0 { -db } else { db },
            v[2],
        ]
    }
}

/// Where the field came from, recorded beside it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FieldProvenance {
    /// Episodes fitted.
    pub episodes: usize,
    /// Grips fitted.
    pub grips: usize,
    /// Particle motions fitted.
    pub samples: usize,
}

#[derive(Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct FieldFile {
    format: u32,
    grid: FieldGrid,
    /// Weight of the zero motion every node's estimate is shrunk toward, in samples.
    prior: f32,
    provenance: FieldProvenance,
}

/// The fitted field.
#[derive(Clone, Debug, PartialEq)]
pub struct GripField {
    /// The grid.
    pub grid: FieldGrid,
    /// Per node: the weighted sum of mirrored motions (m) and the weight.
    nodes: Vec<[f32; 4]>,
    /// Weight, in samples, of a zero motion added at every point: where the data are thin the
    /// field predicts little motion rather than one sample's.
    pub prior: f32,
    /// What it was fitted on.
    pub provenance: FieldProvenance,
}

impl GripField {
    /// An empty field (it predicts no motion) on `grid`.
    pub fn empty(grid: FieldGrid) -> Result<GripField> {
        grid.validate()?;
        Ok(GripField {
            grid,
            nodes: vec![[0.0; 4]; grid.nodes()],
            prior: 1.0,
            provenance: FieldProvenance {
                episodes: 0,
                grips: 0,
                samples: 0,
            },
        })
    }

    /// Adds one grip's observed motion: the same particles at its start and its end.
    pub fn add_grip(
        &mut self,
        grip: &[f32; 5],
        start: &[[f32; 3]],
        end: &[[f32; 3]],
    ) -> Result<()> {
        if start.len() != end.len() {
            return Err(DynamicsError::Data(format!(
                "a grip's start has {} particles and its end {}",
                start.len(),
                end.len()
            )));
        }
        let frame = GripFrame::new(grip);
        for (p, q) in start.iter().zip(end) {
            let v = [q[0] - p[0], q[1] - p[1], q[2] - p[2]];
            if !v.iter().chain(p).all(|x| x.is_finite()) {
                return Err(DynamicsError::Data(
                    "a non-finite particle coordinate in a grip's motion".into(),
                ));
            }
            let (a, b) = frame.ab(p);
            let m = frame.mirrored(a, b, v);
            for (i, c) in self.grid.corners(frame.coords(p, a, b)) {
                let node = &mut self.nodes[i];
                node[0] += c * m[0];
                node[1] += c * m[1];
                node[2] += c * m[2];
                node[3] += c;
            }
        }
        self.provenance.grips += 1;
        self.provenance.samples += start.len();
        Ok(())
    }

    /// Fits a field on `grid` to every grip of the episodes with simulator particles in
    /// `datasets`.
    pub fn fit(datasets: &[Dataset], grid: FieldGrid) -> Result<GripField> {
        let mut field = GripField::empty(grid)?;
        for dataset in datasets {
            field.provenance.episodes += each_grip(dataset, &mut |params, start, end| {
                field.add_grip(params, start, end)
            })?;
        }
        if field.provenance.grips == 0 {
            return Err(DynamicsError::Data(
                "no episode with simulator particles (gt.npy) to fit a grip field to".into(),
            ));
        }
        Ok(field)
    }

    /// How much of the grips' motion in `dataset` the field explains, scored as `eval` scores a
    /// model at a grip's last frame: `1 − Σ EMD(field, end) / Σ EMD(start, end)` over the grips.
    pub fn explained(&self, dataset: &Dataset) -> Result<FieldScore> {
        let mut grips: Vec<ObservedGrip> = Vec::new();
        each_grip(dataset, &mut |params, start, end| {
            grips.push((*params, start.to_vec(), end.to_vec()));
            Ok(())
        })?;
        let pairs: Vec<Result<(f64, f64)>> = grips
            .par_iter()
            .map_init(EmdWorkspace::new, |work, (params, start, end)| {
                let predicted = self.apply(params, start);
                Ok((
                    work.emd(&predicted, end)?.distance,
                    work.emd(start, end)?.distance,
                ))
            })
            .collect();
        let (mut emd, mut still) = (0.0, 0.0);
        for pair in pairs {
            let (e, s) = pair?;
            emd += e;
            still += s;
        }
        if still <= 0.0 {
            return Err(DynamicsError::Data(format!(
                "{}: no grip with simulator particles that moved anything",
                dataset.root.display()
            )));
        }
        Ok(FieldScore {
            grips: grips.len(),
            emd: emd / grips.len() as f64,
            still_emd: still / grips.len() as f64,
            explained: 1.0 - emd / still,
        })
    }

    /// The motion the field predicts for a particle at `p` (world, m) under `grip`.
    fn motion(&self, frame: &GripFrame, p: &[f32; 3]) -> [f32; 3] {
        let (a, b) = frame.ab(p);
        let mut acc = [0.0f32; 4];
        for (i, c) in self.grid.corners(frame.coords(p, a, b)) {
            let node = &self.nodes[i];
            for k in 0..4 {
                acc[k] += c * node[k];
            }
        }
        let norm = 1.0 / (acc[3] + self.prior);
        frame.world(a, b, [acc[0] * norm, acc[1] * norm, acc[2] * norm])
    }

    /// The particles `points` after `grip` (`x, y, z, rz, d`), world, m. Nothing ends below the
    /// table.
    pub fn apply(&self, grip: &[f32; 5], points: &[[f32; 3]]) -> Vec<[f32; 3]> {
        let frame = GripFrame::new(grip);
        points
            .iter()
            .map(|p| {
                let m = self.motion(&frame, p);
                [p[0] + m[0], p[1] + m[1], (p[2] + m[2]).max(0.0)]
            })
            .collect()
    }

    /// Writes [`FIELD`] and [`FIELD_NODES`] into `dir`, each atomically.
    pub fn save(&self, dir: &Path) -> Result<()> {
        let flat: Vec<f32> = self.nodes.iter().flatten().copied().collect();
        write_npy(&dir.join(FIELD_NODES), &[self.nodes.len(), 4], &flat)?;
        let file = FieldFile {
            format: FORMAT,
            grid: self.grid,
            prior: self.prior,
            provenance: self.provenance.clone(),
        };
        let json = serde_json::to_vec_pretty(&file).map_err(|e| DynamicsError::File {
            path: dir.join(FIELD),
            reason: e.to_string(),
        })?;
        write_atomic(&dir.join(FIELD), &json)?;
        Ok(())
    }

    /// Reads the field of the model folder `dir`, or `None` where it has none.
    pub fn load(dir: &Path) -> Result<Option<GripField>> {
        let path = dir.join(FIELD);
        if !path.exists() {
            return Ok(None);
        }
        let bad = |path: &Path, reason: String| DynamicsError::File {
            path: path.to_path_buf(),
            reason,
        };
        let text = std::fs::read(&path).map_err(|e| bad(&path, e.to_string()))?;
        let file: FieldFile =
            serde_json::from_slice(&text).map_err(|e| bad(&path, e.to_string()))?;
        if file.format != FORMAT {
            return Err(bad(
                &path,
                format!("format {}, this build reads {FORMAT}", file.format),
            ));
        }
        file.grid
            .validate()
            .map_err(|e| bad(&path, e.to_string()))?;
        if !(file.prior.is_finite() && file.prior > 0.0) {
            return Err(bad(
                &path,
                format!("prior = {} must be positive", file.prior),
            ));
        }
        let nodes_path = dir.join(FIELD_NODES);
        if !nodes_path.exists() {
            return Err(bad(&nodes_path, format!("missing: {FIELD} names it")));
        }
        let array = read_npy(&nodes_path)?;
        let expected = [file.grid.nodes(), 4];
        if array.shape != expected {
            return Err(bad(
                &nodes_path,
                format!("shape {:?}, the grid needs {expected:?}", array.shape),
            ));
        }
        if array.data.iter().any(|v| !v.is_finite()) {
            return Err(bad(&nodes_path, "a non-finite value".into()));
        }
        Ok(Some(GripField {
            grid: file.grid,
            nodes: array
                .data
                .chunks_exact(4)
                .map(|c| [c[0], c[1], c[2], c[3]])
                .collect(),
            prior: file.prior,
            provenance: file.provenance,
        }))
    }
}

/// A field's accuracy over whole grips ([`GripField::explained`]).
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct FieldScore {
    /// Grips scored.
    pub grips: usize,
    /// Mean EMD of the field's prediction to each grip's end, m.
    pub emd: f64,
    /// Mean EMD of each grip's start held still to its end, m.
    pub still_emd: f64,
    /// The share of the motion explained, pooled over the grips.
    pub explained: f64,
}

/// A grip's parameters and its particles at its start and end.
type ObservedGrip = ([f32; 5], Vec<[f32; 3]>, Vec<[f32; 3]>);

/// What [`each_grip`] calls with a grip's parameters and its particles at its start and end.
type GripVisitor<'a> = dyn FnMut(&[f32; 5], &[[f32; 3]], &[[f32; 3]]) -> Result<()> + 'a;

/// Calls `visit` with every grip of the episodes with simulator particles in `dataset`: its
/// parameters and the tracked particles before it (the object before the first grip, or the
/// previous grip's settled end) and after it (its settled end). Returns the episodes visited.
fn each_grip(dataset: &Dataset, visit: &mut GripVisitor<'_>) -> Result<usize> {
    let mut episodes = 0;
    for (episode, dir) in dataset.episodes.iter().zip(&dataset.dirs) {
        if !episode.has_ground_truth() {
            continue;
        }
        let points = |t: usize| -> Vec<[f32; 3]> {
            episode
                .frame(t)
                .chunks_exact(3)
                .map(|c| [c[0], c[1], c[2]])
                .collect()
        };
        let runs = episode.grip_frames();
        if runs.len() != episode.meta.grips.len() {
            return Err(DynamicsError::Data(format!(
                "{}: {} grips but {} runs of grip frames",
                dir.display(),
                episode.meta.grips.len(),
                runs.len()
            )));
        }
        // The states the closed loop observes: the object before the first grip's fingers came
        // down, and each grip's settled end.
        let initial = episode
            .initial()
            .map_err(|e| DynamicsError::Data(format!("{}: {e}", dir.display())))?;
        let mut start = initial.unwrap_or_else(|| points(0));
        for (k, (grip, &(_, last))) in episode.meta.grips.iter().zip(&runs).enumerate() {
            let end = episode.settled(k).unwrap_or_else(|| points(last));
            let params = [grip.x, grip.y, grip.z, grip.rz, grip.d];
            visit(&params, &start, &end)
                .map_err(|e| DynamicsError::Data(format!("{}: {e}", dir.display())))?;
            start = end;
        }
        episodes += 1;
    }
    Ok(episodes)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn block() -> Vec<[f32; 3]> {
        let mut out = Vec::new();
        for i in 0..10 {
            for j in 0..10 {
                for k in 0..3 {
                    out.push([
                        -0.03 + 0.0066 * i as f32,
                        -0.03 + 0.0066 * j as f32,
                        0.004 + 0.008 * k as f32,
                    ]);
                }
            }
        }
        out
    }

    /// A made-up grip's motion: particles beyond the closed surface are pushed to it.
    fn squeeze(grip: &[f32; 5], points: &[[f32; 3]]) -> Vec<[f32; 3]> {
        let frame = GripFrame::new(grip);
        points
            .iter()
            .map(|p| {
                let (a, b) = frame.ab(p);
                let over = (a.abs() - frame.half_gap).max(0.0);
                let m = frame.world(a, b, [-0.5 * over, 0.1 * over, 0.2 * over]);
                [p[0] + m[0], p[1] + m[1], p[2] + m[2]]
            })
            .collect()
    }

    #[test]
    fn an_empty_field_moves_nothing() {
        let field = GripField::empty(FieldGrid::default()).unwrap();
        let pts = block();
        assert_eq!(field.apply(&[0.0, 0.0, 0.002, 0.3, 0.02], &pts), pts);
    }

    #[test]
    fn a_fitted_field_reproduces_a_motion_it_saw_under_any_turn() {
        // The motion depends only on the grip-frame coordinates, so grips at other centres and
        // turns teach the same field; a grip it never saw is predicted from them.
        let pts = block();
        let mut field = GripField::empty(FieldGrid::default()).unwrap();
        field.prior = 1e-3;
        for k in 0..40 {
            let t = k as f32 / 40.0;
            let grip = [
                0.01 * (t - 0.5),
                -0.008 * t,
                0.002,
                3.0 * t,
                0.016 + 0.011 * t,
            ];
            field.add_grip(&grip, &pts, &squeeze(&grip, &pts)).unwrap();
        }
        let grip = [0.003, -0.002, 0.002, 1.1, 0.0215];
        let truth = squeeze(&grip, &pts);
        let predicted = field.apply(&grip, &pts);
        let moved: f32 = pts.iter().zip(&truth).map(|(p, q)| dist(p, q)).sum();
        let error: f32 = predicted.iter().zip(&truth).map(|(p, q)| dist(p, q)).sum();
        assert!(moved > 0.1, "the test motion is not trivial: {moved}");
        assert!(error < 0.15 * moved, "error {error} against motion {moved}");
    }

    fn dist(p: &[f32; 3], q: &[f32; 3]) -> f32 {
        ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2) + (p[2] - q[2]).powi(2)).sqrt()
    }

    #[test]
    fn the_field_is_mirror_symmetric_like_the_gripper() {
        let pts = block();
        let mut field = GripField::empty(FieldGrid::default()).unwrap();
        let grip = [0.0, 0.0, 0.002, 0.0, 0.02];
        field.add_grip(&grip, &pts, &squeeze(&grip, &pts)).unwrap();
        let m = field.apply(&grip, &[[0.025, 0.01, 0.01], [-0.025, -0.01, 0.01]]);
        assert!((m[0][0] + m[1][0]).abs() < 1e-6 && (m[0][1] + m[1][1]).abs() < 1e-6);
        assert!(m[0][0] < 0.025, "pushed inward: {:?}", m[0]);
    }

    #[test]
    fn a_field_round_trips_through_its_files() {
        let pts = block();
        let mut field = GripField::empty(FieldGrid::default()).unwrap();
        let grip = [0.001, 0.0, 0.002, 0.7, 0.03];
        field.add_grip(&grip, &pts, &squeeze(&grip, &pts)).unwrap();
        let dir = tempfile::tempdir().unwrap();
        field.save(dir.path()).unwrap();
        let back = GripField::load(dir.path()).unwrap().unwrap();
        assert_eq!(back, field);
        assert!(GripField::load(&dir.path().join("none")).unwrap().is_none());
    }

    #[test]
    fn a_truncated_node_file_is_refused_by_name() {
        let field = GripField::empty(FieldGrid::default()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        field.save(dir.path()).unwrap();
        write_npy(&dir.path().join(FIELD_NODES), &[3, 4], &[0.0; 12]).unwrap();
        let err = GripField::load(dir.path()).unwrap_err().to_string();
        assert!(err.contains(FIELD_NODES) && err.contains("shape"), "{err}");
    }

    #[test]
    fn a_grid_with_one_node_is_refused() {
        let mut grid = FieldGrid::default();
        grid.d.nodes = 1;
        let err = GripField::empty(grid).unwrap_err().to_string();
        assert!(err.contains("axis d"), "{err}");
    }
}
