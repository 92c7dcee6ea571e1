//! One training step of the default network at our sizes, to set beside
//! `../shared/anchors/gnn_torch.py` (BENCHMARKS.md): batch 4 graphs of 300 object particles in
//! the 6 × 6 × 2.5 cm block and the 82 tool particles of two closing fingers, relations by the
//! default radii, one predicted step, Adam.
//!
//! `cargo bench -p robocraft-dynamics --bench train_step` prints one JSON line; the anchor's
//! matching command line is printed with it.

use std::time::Instant;

use burn::optim::{AdamConfig, GradientsParams};
use burn::prelude::*;
use rand::{Rng, SeedableRng};
use robocraft_dynamics::direct::DirectModel;
use robocraft_dynamics::graph::{build_relations, Relations};
use robocraft_dynamics::loss::set_losses;
use robocraft_dynamics::tools::ToolPoints;
use robocraft_dynamics::{from_points, DynamicsModel, Gnn, GnnConfig, Normalization};
use robocraft_sim::{FingerSpec, Grip, GripperSpec};

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    // SAFETY: allocator tunables, set before other threads start (as the robocraft binary does).
    unsafe {
        libc_mallopt();
    }
    let config = GnnConfig::default();
    let fingers = [FingerSpec::default(), FingerSpec::default()];
    let tools = ToolPoints::new(&config, &fingers);
    let b = 4;
    let reps = 7;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(0);
    let device = Device::flex().autodiff();
    device.seed(0);
    let model = DynamicsModel::new(
        Gnn::new(&config, &device),
        config.clone(),
        Normalization::default(),
    );
    let mut objects = Vec::new();
    let mut tool_sets = Vec::new();
    for g in 0..b {
        // Spread as perception and the recorder give them: farthest points of a dense sample.
        let dense: Vec<[f32; 3]> = (0..6000)
            .map(|_| {
                [
                    rng.random_range(-0.03..0.03),
                    rng.random_range(-0.03..0.03),
                    rng.random_range(0.0..0.025),
                ]
            })
            .collect();
        let obj: Vec<[f32; 3]> =
            robocraft_geom::ops::farthest_point_sampling(&dense, config.particles, 0)
                .expect("fps")
                .into_iter()
                .map(|i| dense[i])
                .collect();
        // Fingers 2 mm into the block's sides, mid-closing.
        let grip = Grip::new(0.0, 0.0, 0.002, 0.3 * g as f32, 0.05);
        let traj = robocraft_dynamics::tools::grip_tool_points(
            &grip,
            &tools,
            &GripperSpec::default(),
            &fingers,
        )
        .expect("tool points");
        objects.push(obj);
        tool_sets.push(traj[29].clone());
    }
    let mut rel = Relations::default();
    for g in 0..b {
        build_relations(
            &config,
            &objects[g],
            &tool_sets[g],
            g * (config.particles + tools.len()),
            &mut rel,
        );
    }
    let edges_per_graph = rel.len() as f64 / b as f64;
    let obj_refs: Vec<&[[f32; 3]]> = objects.iter().map(|o| o.as_slice()).collect();
    let tool_refs: Vec<&[[f32; 3]]> = tool_sets.iter().map(|o| o.as_slice()).collect();
    let object = from_points(&obj_refs, &device);
    let tool = from_points(&tool_refs, &device);
    let history = Tensor::<3>::random(
        [b, config.particles + tools.len(), 3 * config.n_his],
        burn::tensor::Distribution::Normal(0.0, 1.0),
        &device,
    );
    let target = object.clone().detach().add_scalar(1e-3);

    let mut gnn = model.gnn.clone();
    let mut optimizer = AdamConfig::new().init();
    let mut step_ms = Vec::new();
    let mut fwd_ms = Vec::new();
    let mut loss_ms = Vec::new();
    for _ in 0..reps + 2 {
        let m = DynamicsModel::new(gnn, config.clone(), Normalization::default());
        let t0 = Instant::now();
        let out = m.step(object.clone(), tool.clone(), history.clone());
        let loss = (out.next.clone() - target.clone()).square().mean();
        let grads = GradientsParams::from_grads(loss.backward(), &m.gnn);
        gnn = optimizer.step(1e-4, m.gnn, grads);
        step_ms.push(1e3 * t0.elapsed().as_secs_f64());

        let valid = DynamicsModel::new(gnn.valid(), config.clone(), Normalization::default());
        let t1 = Instant::now();
        let out = valid.step(
            object.clone().inner(),
            tool.clone().inner(),
            history.clone().inner(),
        );
        let _ = out.next.into_data();
        fwd_ms.push(1e3 * t1.elapsed().as_secs_f64());

        let pred = object.clone().detach().require_grad();
        let t2 = Instant::now();
        let l = set_losses(pred.clone(), target.clone().add_scalar(2e-3), true).expect("losses");
        let _ = (l.emd + l.cd).backward();
        loss_ms.push(1e3 * t2.elapsed().as_secs_f64());
    }
    // The direct path `train` takes: weights copied out, forward and backward on the host,
    // gradients handed to the same Adam.
    let history_host: Vec<f32> = history
        .clone()
        .into_data()
        .try_to_vec::<f32>()
        .expect("f32");
    let target_host = robocraft_dynamics::to_points(&target);
    let object_host: Vec<[f32; 3]> = objects.concat();
    let tool_host: Vec<[f32; 3]> = tool_sets.concat();
    let mut direct_ms = Vec::new();
    let mut direct_fwd_ms = Vec::new();
    for _ in 0..3 * reps + 2 {
        let m = DynamicsModel::new(gnn, config.clone(), Normalization::default());
        let t0 = Instant::now();
        let direct = DirectModel::from_model(&m);
        let (next, tape) = direct.step(b, &object_host, &tool_host, &history_host);
        let t1 = Instant::now();
        let scale = 2.0 / (next.len() * 3) as f32;
        let g_next: Vec<[f32; 3]> = next
            .iter()
            .zip(&target_host)
            .map(|(p, t)| [0, 1, 2].map(|a| (p[a] - t[a]) * scale))
            .collect();
        let mut grads = direct.weights.zeros_like();
        direct.step_backward(&tape, &g_next, Some(&mut grads), false);
        let grads = grads.to_gradients(&m.gnn);
        gnn = optimizer.step(1e-4, m.gnn, grads);
        direct_ms.push(1e3 * t0.elapsed().as_secs_f64());
        direct_fwd_ms.push(1e3 * (t1 - t0).as_secs_f64());
    }
    let drop2 = |v: Vec<f64>| median(v[2..].to_vec());
    println!(
        "{{\"bench\":\"robocraft_dynamics\",\"batch\":{b},\"n_obj\":{},\"n_tool\":{},\"edges_per_graph\":{edges_per_graph:.1},\"pstep\":{},\"threads\":{},\"forward_ms\":{:.2},\"fwd_bwd_adam_ms\":{:.2},\"emd_plus_chamfer_fwd_bwd_ms\":{:.2},\"direct_forward_ms\":{:.2},\"direct_fwd_bwd_adam_ms\":{:.2}}}",
        config.particles,
        tools.len(),
        config.pstep,
        rayon::current_num_threads(),
        drop2(fwd_ms),
        drop2(step_ms),
        drop2(loss_ms),
        drop2(direct_fwd_ms),
        drop2(direct_ms),
    );
    println!(
        "anchor: MALLOC_MMAP_MAX_=0 MALLOC_TRIM_THRESHOLD_=100000000000 MALLOC_TOP_PAD_=268435456 python3 ../shared/anchors/gnn_torch.py --graph random --n-edges {:.0} --n-obj {} --n-grip {} --pstep {} --plan 10",
        edges_per_graph,
        config.particles,
        tools.len(),
        config.pstep
    );
}

#[cfg(all(target_os = "linux", target_env = "gnu"))]
unsafe fn libc_mallopt() {
    extern "C" {
        fn mallopt(param: i32, value: i32) -> i32;
    }
    // M_MMAP_MAX = -4, M_TRIM_THRESHOLD = -1, M_TOP_PAD = -2 (glibc malloc.h).
    mallopt(-4, 0);
    mallopt(-1, i32::MAX);
    mallopt(-2, 256 << 20);
}
