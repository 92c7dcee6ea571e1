//! Metrics against SciPy's values (`tests/data/expected.json`, made by `tests/data/make_expected.py`), relative 1e-5.

use std::path::PathBuf;

use robocraft_geom::{chamfer, emd, hausdorff, Points};

fn data(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(name)
}

#[test]
fn chamfer_emd_hausdorff_match_scipy() {
    let expected: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(data("expected.json")).unwrap()).unwrap();
    for case in ["uniform_300", "shifted_1000"] {
        let a = Points::read(&data(&format!("{case}_a.npy"))).unwrap();
        let b = Points::read(&data(&format!("{case}_b.npy"))).unwrap();
        let got = [
            ("cd", chamfer(&a, &b).unwrap()),
            ("emd", emd(&a, &b).unwrap().distance),
            ("hd", hausdorff(&a, &b).unwrap()),
        ];
        for (key, value) in got {
            let want = expected[case][key].as_f64().unwrap();
            let rel = (value - want).abs() / want;
            assert!(
                rel < 1e-5,
                "{case} {key}: {value} vs SciPy {want} (relative {rel:.2e})"
            );
        }
    }
}

#[test]
fn emd_assignment_is_a_permutation_attaining_the_distance() {
    let a = Points::read(&data("uniform_300_a.npy")).unwrap();
    let b = Points::read(&data("uniform_300_b.npy")).unwrap();
    let e = emd(&a, &b).unwrap();
    let mut seen = e.assignment.clone();
    seen.sort_unstable();
    assert_eq!(seen, (0..a.len()).collect::<Vec<_>>());
    let mean: f64 = e
        .assignment
        .iter()
        .enumerate()
        .map(|(i, &j)| {
            (0..3)
                .map(|k| ((a[i][k] - b[j][k]) as f64).powi(2))
                .sum::<f64>()
                .sqrt()
        })
        .sum::<f64>()
        / a.len() as f64;
    assert!((mean - e.distance).abs() < 1e-12);
}
