//! `robocraft metrics A B [--json]`.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use robocraft_geom::metrics::{chamfer_and_hausdorff, emd};
use robocraft_geom::Points;

/// Arguments of `robocraft metrics`.
#[derive(Args)]
pub struct MetricsArgs {
    /// First cloud: an (N, 3) .npy (float32 or float64) or a .ply, metres.
    pub a: PathBuf,
    /// Second cloud, same formats.
    pub b: PathBuf,
    /// Print one JSON object on stdout: {"cd", "emd", "hd", "n_a", "n_b"}.
    #[arg(long)]
    pub json: bool,
    /// Leave out the EMD (which needs equal counts) and report only CD and HD; "emd" is null.
    #[arg(long)]
    pub skip_emd: bool,
}

/// Reads both clouds and prints their distances.
pub fn run(args: &MetricsArgs) -> Result<()> {
    let a = Points::read(&args.a).context("reading the first cloud")?;
    let b = Points::read(&args.b).context("reading the second cloud")?;
    if !args.skip_emd && a.len() != b.len() {
        bail!(
            "EMD needs clouds of equal size: {} has {} points and {} has {}; pass --skip-emd for CD and HD only",
            args.a.display(),
            a.len(),
            args.b.display(),
            b.len()
        );
    }
    let (cd, hd) = chamfer_and_hausdorff(&a, &b)?;
    let emd = if args.skip_emd {
        None
    } else {
        Some(emd(&a, &b)?.distance)
    };
    tracing::info!(n_a = a.len(), n_b = b.len(), "metrics computed");
    if args.json {
        println!(
            "{}",
            serde_json::json!({"cd": cd, "emd": emd, "hd": hd, "n_a": a.len(), "n_b": b.len()})
        );
    } else {
        eprintln!("points  {} vs {}", a.len(), b.len());
        eprintln!("cd      {cd:.6} m   (Chamfer: mean nearest distance, both ways, summed)");
        match emd {
            Some(e) => eprintln!(
                "emd     {e:.6} m   (Earth Mover's: mean distance of the optimal matching)"
            ),
            None => eprintln!("emd     skipped"),
        }
        eprintln!("hd      {hd:.6} m   (Hausdorff: largest nearest distance, both ways, summed)");
    }
    Ok(())
}
