//! Perceived particles scored: against the true particles (the paper's Table I), from frame to
//! frame, and the motion floor a dynamics model scored against perceived frames cannot go under.

use robocraft_geom::metrics::{chamfer, EmdWorkspace};
use serde::Serialize;

use crate::error::Result;
use crate::motion::{Carry, CARRY_NEIGHBORS};

/// Frame gaps over which particles' frame-to-frame motion is measured.
pub const STEP_LAGS: [usize; 2] = [1, 4];

/// CD, EMD and HD of one cloud against another, with HD's two directed parts, m.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct FrameScores {
    /// Chamfer distance.
    pub cd: f64,
    /// Earth Mover's distance.
    pub emd: f64,
    /// Hausdorff distance: the sum of the two parts.
    pub hd: f64,
    /// The first cloud's worst point to the second (material put where there is none).
    pub hd_from_first: f64,
    /// The second cloud's worst point to the first (material left uncovered).
    pub hd_from_second: f64,
}

impl FrameScores {
    /// The scores of `a` against `b`.
    pub fn of(a: &[[f32; 3]], b: &[[f32; 3]], work: &mut EmdWorkspace) -> Result<FrameScores> {
        let (s, [from_a, from_b]) = work.scores_with_hd_parts(a, b)?;
        Ok(FrameScores {
            cd: s.cd,
            emd: s.emd,
            hd: s.hd,
            hd_from_first: from_a,
            hd_from_second: from_b,
        })
    }
}

/// Means of a set of [`FrameScores`], m; NaN for an empty set.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct MeanScores {
    /// Mean CD.
    pub cd: f64,
    /// Mean EMD.
    pub emd: f64,
    /// Mean HD.
    pub hd: f64,
    /// Mean of the first cloud's directed part of HD.
    pub hd_from_first: f64,
    /// Mean of the second cloud's directed part.
    pub hd_from_second: f64,
    /// Frames averaged.
    pub frames: usize,
}

/// The mean of `scores`.
pub fn mean_scores<'a>(scores: impl IntoIterator<Item = &'a FrameScores>) -> MeanScores {
    let mut sum = FrameScores::default();
    let mut n = 0usize;
    for s in scores {
        sum.cd += s.cd;
        sum.emd += s.emd;
        sum.hd += s.hd;
        sum.hd_from_first += s.hd_from_first;
        sum.hd_from_second += s.hd_from_second;
        n += 1;
    }
    let m = |v: f64| if n == 0 { f64::NAN } else { v / n as f64 };
    MeanScores {
        cd: m(sum.cd),
        emd: m(sum.emd),
        hd: m(sum.hd),
        hd_from_first: m(sum.hd_from_first),
        hd_from_second: m(sum.hd_from_second),
        frames: n,
    }
}

/// One scored frame of a grip: how many frames after the grip's first it is, and its scores.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct HorizonScores {
    /// Frames since the grip's first.
    pub step: usize,
    /// The scores at that frame.
    pub scores: FrameScores,
}

/// The motion floor of perceived frames, accumulated over grips: each grip's first perceived
/// frame carried along the true particles' motion (each particle by the inverse-distance blend
/// of its nearest true particles' displacement), scored every `step` frames against the
/// perceived frame. A model that knew the material's motion exactly scores about this; what a
/// frame does not share with its grip's first frame is out of its reach.
#[derive(Clone, Debug, Default)]
pub struct MotionFloor {
    /// The carried first frame against each scored frame.
    pub floor: Vec<HorizonScores>,
    /// The first frame held still against the same frames: what a model must beat.
    pub still: Vec<HorizonScores>,
    /// Each scored frame's previous scored one (`step` frames back) carried along the true
    /// motion to it: how predictable the frames are one model step ahead.
    pub one_step: Vec<HorizonScores>,
}

impl MotionFloor {
    /// Adds one episode: `perceived` and `truth` its frames (each the same particles' count
    /// per frame), `grips` the first and last frame of each grip, scored every `step` frames.
    pub fn add_episode(
        &mut self,
        perceived: &[Vec<[f32; 3]>],
        truth: &[Vec<[f32; 3]>],
        grips: &[(usize, usize)],
        step: usize,
        work: &mut EmdWorkspace,
    ) -> Result<()> {
        let step = step.max(1);
        for &(first, last) in grips {
            let carry = Carry::new(&perceived[first], &truth[first], CARRY_NEIGHBORS)?;
            for t in (first + step..=last).step_by(step) {
                let carried = carry.along(&truth[first], &truth[t])?;
                let before = t - step;
                let one_step = Carry::new(&perceived[before], &truth[before], CARRY_NEIGHBORS)?
                    .along(&truth[before], &truth[t])?;
                let at = |scores| HorizonScores {
                    step: t - first,
                    scores,
                };
                self.one_step
                    .push(at(FrameScores::of(&one_step, &perceived[t], work)?));
                self.floor
                    .push(at(FrameScores::of(&carried, &perceived[t], work)?));
                self.still
                    .push(at(FrameScores::of(&perceived[first], &perceived[t], work)?));
            }
        }
        Ok(())
    }

    /// The means of `series` (one of this floor's three) at each horizon, in increasing order.
    pub fn by_horizon(series: &[HorizonScores]) -> Vec<(usize, MeanScores)> {
        let mut steps: Vec<usize> = series.iter().map(|h| h.step).collect();
        steps.sort_unstable();
        steps.dedup();
        steps
            .into_iter()
            .map(|step| {
                let at = series.iter().filter(|h| h.step == step).map(|h| &h.scores);
                (step, mean_scores(at))
            })
            .collect()
    }
}

/// The Chamfer distance between every pair of `frames` [`STEP_LAGS`] apart, one list a lag:
/// how far the particles move from frame to frame.
pub fn step_chamfers(frames: &[Vec<[f32; 3]>]) -> Result<[Vec<f64>; 2]> {
    let mut out: [Vec<f64>; 2] = Default::default();
    for (lag, cds) in STEP_LAGS.iter().zip(out.iter_mut()) {
        for pair in frames.windows(lag + 1) {
            cds.push(chamfer(&pair[0], &pair[*lag])?);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud(shift: f32) -> Vec<[f32; 3]> {
        (0..60)
            .map(|i| {
                let t = i as f32;
                [
                    (t * 0.37).sin() * 0.02 + shift,
                    (t * 0.71).cos() * 0.02,
                    0.001 * (i % 7) as f32,
                ]
            })
            .collect()
    }

    #[test]
    fn frames_equal_to_the_truth_have_a_zero_floor_and_the_still_score_of_the_motion() {
        // The true particles move 1 mm a frame along x; the perceived frames are the truth.
        let truth: Vec<Vec<[f32; 3]>> = (0..9).map(|t| cloud(0.001 * t as f32)).collect();
        let mut floor = MotionFloor::default();
        let mut work = EmdWorkspace::new();
        floor
            .add_episode(&truth, &truth, &[(0, 8)], 4, &mut work)
            .unwrap();
        assert_eq!(floor.floor.len(), 2);
        let steps: Vec<usize> = floor.floor.iter().map(|h| h.step).collect();
        assert_eq!(steps, [4, 8]);
        let m = mean_scores(floor.floor.iter().map(|h| &h.scores));
        assert!(m.cd < 1e-6 && m.emd < 1e-6 && m.hd < 1e-6, "{m:?}");
        let still = MotionFloor::by_horizon(&floor.still);
        // Held still, a rigid shift of 4 and 8 mm is matched one to one: EMD is the shift.
        assert!((still[0].1.emd - 0.004).abs() < 1e-5, "{still:?}");
        assert!((still[1].1.emd - 0.008).abs() < 1e-5, "{still:?}");
        let parts = still[1].1;
        assert!((parts.hd_from_first + parts.hd_from_second - parts.hd).abs() < 1e-12);
        assert!(mean_scores(&[]).cd.is_nan());
    }

    #[test]
    fn step_chamfers_pair_frames_one_and_four_apart() {
        let frames: Vec<Vec<[f32; 3]>> = (0..6).map(|_| cloud(0.0)).collect();
        let [one, four] = step_chamfers(&frames).unwrap();
        assert_eq!((one.len(), four.len()), (5, 2));
        assert!(one.iter().chain(&four).all(|&c| c == 0.0));
    }
}
