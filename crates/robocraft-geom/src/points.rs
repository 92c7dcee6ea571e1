//! `Points`: an N × 3 cloud in metres, and its files.

use std::ops::Deref;
use std::path::Path;

use crate::error::{GeomError, Result};
use crate::io::npy::{read_npy, write_npy};
use crate::io::ply::{read_ply, write_ply, PlyEncoding};

/// A point cloud: N points, x y z each, `f32`, metres, in whatever frame its name says.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Points(Vec<[f32; 3]>);

impl Points {
    /// Wraps a list of points.
    pub fn new(points: Vec<[f32; 3]>) -> Self {
        Points(points)
    }

    /// Builds from a flat `[x0, y0, z0, x1, …]` slice; its length must be a multiple of 3.
    pub fn from_flat(flat: &[f32]) -> Option<Self> {
        (flat.len() % 3 == 0)
            .then(|| Points(flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()))
    }

    /// The points as a flat `[x0, y0, z0, x1, …]` vector.
    pub fn to_flat(&self) -> Vec<f32> {
        self.0.iter().flatten().copied().collect()
    }

    /// Gives the points back.
    pub fn into_inner(self) -> Vec<[f32; 3]> {
        self.0
    }

    /// The points at `indices`, in that order.
    pub fn select(&self, indices: &[usize]) -> Points {
        Points(indices.iter().map(|&i| self.0[i]).collect())
    }

    /// Mean of the points; `None` when empty.
    pub fn centroid(&self) -> Option<[f32; 3]> {
        if self.0.is_empty() {
            return None;
        }
        let mut sum = [0f64; 3];
        for p in &self.0 {
            for k in 0..3 {
                sum[k] += p[k] as f64;
            }
        }
        let n = self.0.len() as f64;
        Some(sum.map(|s| (s / n) as f32))
    }

    /// Axis-aligned bounds `(min, max)`; `None` when empty.
    pub fn bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        bounds(&self.0)
    }

    /// Checks the cloud is non-empty and every coordinate finite; `what` names it in the error.
    pub fn validate(&self, what: &str) -> Result<()> {
        if self.0.is_empty() {
            return Err(GeomError::Empty { what: what.into() });
        }
        check_finite(&self.0, what)
    }

    /// Reads an (N, 3) `.npy` (float32 or float64) or a `.ply` file, chosen by extension.
    ///
    /// The cloud is checked: an empty cloud, a wrong shape or a non-finite coordinate is an
    /// error that names the file.
    pub fn read(path: &Path) -> Result<Points> {
        let points = match extension(path).as_deref() {
            Some("npy") => {
                let array = read_npy(path)?;
                if array.shape.len() != 2 || array.shape[1] != 3 {
                    return Err(GeomError::format(
                        path,
                        format!("expected shape (N, 3), found {:?}", array.shape),
                    ));
                }
                Points::from_flat(&array.data).expect("shape (N, 3)")
            }
            Some("ply") => read_ply(path)?.points,
            _ => {
                return Err(GeomError::format(
                    path,
                    "unknown point-cloud extension; expected .npy or .ply",
                ))
            }
        };
        points.validate(&path.display().to_string())?;
        Ok(points)
    }

    /// Writes the cloud as `.npy` (float32, (N, 3)) or binary `.ply`, chosen by extension, atomically.
    pub fn write(&self, path: &Path) -> Result<()> {
        match extension(path).as_deref() {
            Some("npy") => write_npy(path, &[self.0.len(), 3], &self.to_flat()),
            Some("ply") => write_ply(
                path,
                &crate::io::ply::PlyCloud {
                    points: self.clone(),
                    colors: None,
                    normals: None,
                },
                PlyEncoding::BinaryLittleEndian,
            ),
            _ => Err(GeomError::format(
                path,
                "unknown point-cloud extension; expected .npy or .ply",
            )),
        }
    }
}

fn extension(path: &Path) -> Option<String> {
    path.extension()
        .map(|e| e.to_string_lossy().to_ascii_lowercase())
}

impl Deref for Points {
    type Target = [[f32; 3]];
    fn deref(&self) -> &Self::Target {
        &self.0
    }
}

impl From<Vec<[f32; 3]>> for Points {
    fn from(points: Vec<[f32; 3]>) -> Self {
        Points(points)
    }
}

impl FromIterator<[f32; 3]> for Points {
    fn from_iter<I: IntoIterator<Item = [f32; 3]>>(iter: I) -> Self {
        Points(iter.into_iter().collect())
    }
}

/// Axis-aligned bounds `(min, max)` of a slice of points; `None` when empty.
pub fn bounds(points: &[[f32; 3]]) -> Option<([f32; 3], [f32; 3])> {
    let first = *points.first()?;
    Some(points.iter().fold((first, first), |(mut lo, mut hi), p| {
        for k in 0..3 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
        (lo, hi)
    }))
}

/// An error naming `what` and its first point with a non-finite coordinate, if any.
pub(crate) fn check_finite(points: &[[f32; 3]], what: &str) -> Result<()> {
    match points
        .iter()
        .enumerate()
        .find(|(_, p)| !p.iter().all(|v| v.is_finite()))
    {
        Some((index, p)) => Err(GeomError::NonFinite {
            what: what.into(),
            index,
            x: p[0],
            y: p[1],
            z: p[2],
        }),
        None => Ok(()),
    }
}

/// Squared Euclidean distance.
#[inline]
pub fn dist2(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    let dz = a[2] - b[2];
    dx * dx + dy * dy + dz * dz
}

#[cfg(test)]
mod tests {
    use super::*;

    fn temp(name: &str) -> std::path::PathBuf {
        let dir = std::env::temp_dir().join(format!("robocraft-points-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir.join(name)
    }

    #[test]
    fn npy_and_ply_round_trip() {
        let cloud = Points::new(vec![[0.0, 1.0, 2.0], [-0.5, 0.25, 1e-3], [3.0, -4.0, 5.5]]);
        for name in ["c.npy", "c.ply"] {
            let path = temp(name);
            cloud.write(&path).unwrap();
            assert_eq!(Points::read(&path).unwrap(), cloud, "{name}");
        }
    }

    #[test]
    fn read_rejects_wrong_shape_nan_and_empty() {
        let wrong = temp("wrong.npy");
        write_npy(&wrong, &[2, 2], &[0.0; 4]).unwrap();
        let e = Points::read(&wrong).unwrap_err().to_string();
        assert!(e.contains("wrong.npy") && e.contains("(N, 3)"), "{e}");

        let nan = temp("nan.npy");
        write_npy(&nan, &[2, 3], &[0.0, 0.0, 0.0, 1.0, f32::NAN, 0.0]).unwrap();
        let e = Points::read(&nan).unwrap_err().to_string();
        assert!(e.contains("nan.npy") && e.contains("point 1"), "{e}");

        let empty = temp("empty.npy");
        write_npy(&empty, &[0, 3], &[]).unwrap();
        let e = Points::read(&empty).unwrap_err().to_string();
        assert!(e.contains("empty.npy") && e.contains("empty"), "{e}");

        let missing = temp("missing.npy");
        let e = Points::read(&missing).unwrap_err().to_string();
        assert!(e.contains("missing.npy"), "{e}");
    }

    #[test]
    fn centroid_and_bounds() {
        let c = Points::new(vec![[0.0, 0.0, 0.0], [2.0, -2.0, 4.0]]);
        assert_eq!(c.centroid(), Some([1.0, -1.0, 2.0]));
        assert_eq!(c.bounds(), Some(([0.0, -2.0, 0.0], [2.0, 0.0, 4.0])));
        assert_eq!(Points::default().centroid(), None);
    }
}
