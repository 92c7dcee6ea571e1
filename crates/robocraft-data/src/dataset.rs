//! Datasets: every complete episode under a folder, split by episode, with normalisation
//! statistics.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::episode::{DataError, Episode};

/// Episodes read from disk, in the order of their folder names.
#[derive(Clone, Debug)]
pub struct Dataset {
    /// What was opened.
    pub root: PathBuf,
    /// Each episode's folder.
    pub dirs: Vec<PathBuf>,
    /// The episodes, validated.
    pub episodes: Vec<Episode>,
    /// Folders that look like episodes but are not complete (a collection still running or
    /// killed): left out, and listed so a caller can say so.
    pub incomplete: Vec<PathBuf>,
}

impl Dataset {
    /// Opens an episode folder, or a data root whose sub-folders (to any depth, e.g. one per
    /// shard) hold episodes. Every complete episode must be valid; none found is an error.
    pub fn open(path: &Path) -> Result<Dataset, DataError> {
        if !path.is_dir() {
            return Err(DataError::File {
                path: path.to_path_buf(),
                reason: "not a folder".into(),
            });
        }
        let mut dirs = Vec::new();
        let mut incomplete = Vec::new();
        find_episodes(path, &mut dirs, &mut incomplete)?;
        if dirs.is_empty() {
            return Err(DataError::File {
                path: path.to_path_buf(),
                reason: if incomplete.is_empty() {
                    "holds no episode (no episode.json below it)".into()
                } else {
                    format!(
                        "holds no complete episode ({} incomplete)",
                        incomplete.len()
                    )
                },
            });
        }
        let episodes = dirs
            .iter()
            .map(|d| Episode::read(d))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Dataset {
            root: path.to_path_buf(),
            dirs,
            episodes,
            incomplete,
        })
    }

    /// Episodes.
    pub fn len(&self) -> usize {
        self.episodes.len()
    }

    /// Whether there is no episode (never, for an opened dataset).
    pub fn is_empty(&self) -> bool {
        self.episodes.is_empty()
    }

    /// Frames over all episodes.
    pub fn frames(&self) -> usize {
        self.episodes.iter().map(Episode::frames).sum()
    }

    /// The episodes' names relative to the root (`episode_0007`, `shard1/episode_0003`).
    pub fn names(&self) -> Vec<String> {
        self.dirs
            .iter()
            .map(|d| {
                d.strip_prefix(&self.root)
                    .unwrap_or(d)
                    .to_string_lossy()
                    .replace('\\', "/")
            })
            .collect()
    }

    /// Splits by episode (never by frame: neighbouring frames of one episode are nearly equal,
    /// so a frame split leaks training data into validation).
    pub fn split(&self, params: &SplitParams) -> Result<Split, DataError> {
        params.validate()?;
        Ok(split_names(&self.names(), params))
    }

    /// Statistics over some episodes (by index), typically the training split.
    pub fn stats(&self, episodes: &[usize]) -> Result<Stats, DataError> {
        let mut acc = StatsAccumulator::default();
        for &i in episodes {
            let ep = self.episodes.get(i).ok_or_else(|| {
                DataError::Config(format!(
                    "episode {i} is not in the dataset of {}",
                    self.len()
                ))
            })?;
            acc.add(ep);
        }
        acc.finish()
    }
}

fn find_episodes(
    dir: &Path,
    found: &mut Vec<PathBuf>,
    incomplete: &mut Vec<PathBuf>,
) -> Result<(), DataError> {
    if Episode::is_complete(dir) {
        found.push(dir.to_path_buf());
        return Ok(());
    }
    if dir.join("gt.npy").exists() || dir.join("frames").is_dir() {
        incomplete.push(dir.to_path_buf());
        return Ok(());
    }
    let entries = std::fs::read_dir(dir).map_err(|e| DataError::File {
        path: dir.to_path_buf(),
        reason: e.to_string(),
    })?;
    let mut subdirs: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    subdirs.sort();
    for d in subdirs {
        find_episodes(&d, found, incomplete)?;
    }
    Ok(())
}

/// Fractions of episodes held out, and the seed that assigns them.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SplitParams {
    /// Fraction of episodes for validation.
    pub valid: f64,
    /// Fraction of episodes for testing.
    pub test: f64,
    /// Seed of the assignment.
    pub seed: u64,
}

impl Default for SplitParams {
    fn default() -> Self {
        SplitParams {
            valid: 0.1,
            test: 0.1,
            seed: 0,
        }
    }
}

impl SplitParams {
    fn validate(&self) -> Result<(), DataError> {
        if !(self.valid >= 0.0 && self.test >= 0.0 && self.valid + self.test < 1.0) {
            return Err(DataError::Config(format!(
                "split fractions valid {} and test {} must be >= 0 and leave some training data",
                self.valid, self.test
            )));
        }
        Ok(())
    }
}

/// Episode indices of each split, ascending.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Split {
    /// Training episodes.
    pub train: Vec<usize>,
    /// Validation episodes.
    pub valid: Vec<usize>,
    /// Test episodes.
    pub test: Vec<usize>,
}

fn name_hash(seed: u64, name: &str) -> u64 {
    let mut h = seed ^ 0xcbf2_9ce4_8422_2325;
    for b in name.bytes() {
        h = (h ^ b as u64).wrapping_mul(0x0100_0000_01b3);
    }
    // Final avalanche (SplitMix64), so neighbouring names spread over the range.
    h = (h ^ (h >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    h = (h ^ (h >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    h ^ (h >> 31)
}

/// Ranks the episodes by a hash of (seed, name) and deals the lowest `round(test · n)` to test,
/// the next `round(valid · n)` to validation (at least one each when the fraction is positive
/// and there are three or more episodes), the rest to training. The assignment depends only on
/// the names and the seed, never on the order the folders were listed in.
pub fn split_names(names: &[String], params: &SplitParams) -> Split {
    let n = names.len();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&i| (name_hash(params.seed, &names[i]), i));
    let count = |f: f64| {
        let c = (f * n as f64).round() as usize;
        if f > 0.0 && n >= 3 {
            c.max(1)
        } else {
            c
        }
    };
    let n_test = count(params.test).min(n.saturating_sub(1));
    let n_valid = count(params.valid).min(n.saturating_sub(1 + n_test));
    let mut split = Split {
        test: order[..n_test].to_vec(),
        valid: order[n_test..n_test + n_valid].to_vec(),
        train: order[n_test + n_valid..].to_vec(),
    };
    split.test.sort_unstable();
    split.valid.sort_unstable();
    split.train.sort_unstable();
    split
}

/// Mean and standard deviation per axis.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct MeanStd {
    /// Mean, per axis.
    pub mean: [f64; 3],
    /// Standard deviation, per axis.
    pub std: [f64; 3],
}

/// Normalisation statistics of a set of episodes, m: the dynamics model's inputs and targets
/// are standardised by these.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    /// Tracked particle positions over all frames.
    pub position: MeanStd,
    /// Per-frame displacement of the tracked particles, within a grip.
    pub displacement: MeanStd,
    /// Per-frame displacement of the fingers' positions, within a grip.
    pub tool_displacement: MeanStd,
    /// Frames counted.
    pub frames: usize,
    /// Frame-to-frame steps counted (consecutive frames of one grip).
    pub steps: usize,
}

#[derive(Default)]
struct Moments {
    n: f64,
    sum: [f64; 3],
    sum2: [f64; 3],
}

impl Moments {
    fn add(&mut self, v: [f64; 3]) {
        self.n += 1.0;
        for ((s, s2), x) in self.sum.iter_mut().zip(&mut self.sum2).zip(v) {
            *s += x;
            *s2 += x * x;
        }
    }

    fn finish(&self) -> MeanStd {
        let n = self.n.max(1.0);
        let mean = self.sum.map(|s| s / n);
        let std = [0, 1, 2].map(|a| (self.sum2[a] / n - mean[a] * mean[a]).max(0.0).sqrt());
        MeanStd { mean, std }
    }
}

#[derive(Default)]
struct StatsAccumulator {
    position: Moments,
    displacement: Moments,
    tool: Moments,
    frames: usize,
    steps: usize,
}

impl StatsAccumulator {
    fn add(&mut self, ep: &Episode) {
        let (n, f) = (ep.tracked(), ep.fingers());
        let point = |buf: &[f32], i: usize| {
            [
                buf[3 * i] as f64,
                buf[3 * i + 1] as f64,
                buf[3 * i + 2] as f64,
            ]
        };
        for t in 0..ep.frames() {
            let x = ep.frame(t);
            for i in 0..n {
                self.position.add(point(x, i));
            }
            self.frames += 1;
            if t + 1 < ep.frames() && ep.meta.frames[t].grip == ep.meta.frames[t + 1].grip {
                let y = ep.frame(t + 1);
                for i in 0..n {
                    let (a, b) = (point(x, i), point(y, i));
                    self.displacement
                        .add([b[0] - a[0], b[1] - a[1], b[2] - a[2]]);
                }
                for k in 0..f {
                    let a = &ep.tools[(t * f + k) * 7..];
                    let b = &ep.tools[((t + 1) * f + k) * 7..];
                    self.tool.add([0, 1, 2].map(|c| (b[c] - a[c]) as f64));
                }
                self.steps += 1;
            }
        }
    }

    fn finish(self) -> Result<Stats, DataError> {
        if self.frames == 0 {
            return Err(DataError::Config("statistics of no episodes".into()));
        }
        Ok(Stats {
            position: self.position.finish(),
            displacement: self.displacement.finish(),
            tool_displacement: self.tool.finish(),
            frames: self.frames,
            steps: self.steps,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(n: usize) -> Vec<String> {
        (0..n).map(|i| format!("episode_{i:04}")).collect()
    }

    #[test]
    fn splits_are_disjoint_complete_and_stable() {
        let p = SplitParams::default();
        let s = split_names(&names(50), &p);
        assert_eq!((s.train.len(), s.valid.len(), s.test.len()), (40, 5, 5));
        let mut all: Vec<usize> = s
            .train
            .iter()
            .chain(&s.valid)
            .chain(&s.test)
            .copied()
            .collect();
        all.sort_unstable();
        assert_eq!(all, (0..50).collect::<Vec<_>>());
        // The listing order does not matter: reversed names give the same names per split.
        let mut rev = names(50);
        rev.reverse();
        let r = split_names(&rev, &p);
        let by_name = |s: &Split, ns: &[String]| {
            let mut v: Vec<String> = s.test.iter().map(|&i| ns[i].clone()).collect();
            v.sort();
            v
        };
        assert_eq!(by_name(&s, &names(50)), by_name(&r, &rev));
        // Another seed, another split.
        let other = split_names(
            &names(50),
            &SplitParams {
                seed: 1,
                ..p.clone()
            },
        );
        assert_ne!(other.test, s.test);
        // Tiny datasets still hold one episode out of each split.
        let t = split_names(&names(3), &p);
        assert_eq!((t.train.len(), t.valid.len(), t.test.len()), (1, 1, 1));
        let one = split_names(&names(1), &p);
        assert_eq!(one.train, vec![0]);
    }
}
