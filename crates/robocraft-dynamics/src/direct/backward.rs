//! The backward pass of one model step on host buffers.

use rayon::prelude::*;

use super::kernels::{buffer, chain_backward, one, recycle, relu_mask, split_rows, Taped};
use super::relations::{receiver_nodes, sender_nodes, span, Edges};
use super::{links, DirectModel, HostGnn, HostLinear, StepInputGrads, StepTape};

impl DirectModel {
    /// Backward of [`step`](Self::step): adds the weight gradients to `grads` (skipped if
    /// `None`) and returns the gradients of the inputs, given `g_next` `[B·N]`, the gradient of
    /// the next positions. `inputs` false skips the inputs' gradients (when nothing upstream
    /// needs them).
    ///
    /// # Panics
    /// If `grads` is given for a tape not kept with [`Taping::Weights`].
    pub fn step_backward(
        &self,
        tape: &StepTape,
        g_next: &[[f32; 3]],
        mut grads: Option<&mut HostGnn>,
        inputs: bool,
    ) -> StepInputGrads {
        let cfg = &self.config;
        let w = &self.weights;
        let h = cfg.hidden;
        let (b, n, v) = (tape.b, tape.n, tape.v);
        let rows = b * v;
        let his = 3 * cfg.n_his;
        assert!(
            grads.is_none() || !tape.inputs_only,
            "weight gradients need a step taped with Taping::Weights"
        );
        let mut out = StepInputGrads {
            object: g_next.to_vec(),
            history: Vec::new(),
            tool: Vec::new(),
        };
        if tape.skipped {
            if inputs {
                out.history = vec![0.0; rows * his];
                out.tool = vec![[0.0; 3]; rows - b * n];
            }
            return out;
        }
        let norm = &self.normalization;

        // Motion: clamp, gate and the output scale.
        let mut g_raw = vec![0.0f32; b * n * 3];
        for (i, gn) in g_next.iter().enumerate() {
            for a in 0..3 {
                if tape.inside[i * 3 + a] {
                    g_raw[i * 3 + a] = gn[a] * tape.gate[i / n] * norm.displacement_std[a];
                }
            }
        }
        let acts: Vec<&[f32]> = tape.pred_act[1..].iter().map(|a| a.as_slice()).collect();
        let mut layer_grads: Vec<&mut HostLinear> = grads
            .as_deref_mut()
            .map_or_else(Vec::new, |g| g.predictor.iter_mut().collect());
        let g_object = chain_backward(
            &links(&w.predictor, false),
            &tape.pred_act[0],
            Taped::Outputs(&acts),
            b * n,
            &g_raw,
            &mut layer_grads,
            true,
        );
        let mut g_effect = vec![0.0f32; rows * h];
        for gi in 0..b {
            g_effect[gi * v * h..(gi * v + n) * h]
                .copy_from_slice(&g_object[gi * n * h..(gi + 1) * n * h]);
        }

        // Propagation, last step first.
        let edges = &tape.edges;
        let e = edges.len();
        let cuts = Edges::node_cuts(rows);
        let edge_cuts: Vec<usize> = cuts.iter().map(|&c| edges.receiver_start[c]).collect();
        let mut g_code = buffer(e * h);
        if cfg.pstep == 0 {
            g_code.fill(0.0);
        }
        let mut g_particle_code = vec![0.0f32; rows * h];
        let mut g_rs = vec![0.0f32; rows * 2 * h];
        for p in (0..cfg.pstep).rev() {
            relu_mask(&mut g_effect, &tape.effect_out[p]);
            g_particle_code
                .iter_mut()
                .zip(&g_effect)
                .for_each(|(a, g)| *a += g);
            let g_agg = chain_backward(
                &[(&w.particle_effect, false)],
                // Read only for the weight gradients, the one use of the aggregates.
                tape.aggregates.get(p).map_or(&[][..], |a| a),
                Taped::Outputs(&[&[]]),
                rows,
                &g_effect,
                &mut one(&mut grads, |g| &mut g.particle_effect),
                true,
            );
            let passed = &tape.passed[p];
            // Receivers: their own term, and the relation codes.
            split_rows(&mut g_code, h, &edge_cuts)
                .into_par_iter()
                .zip(split_rows(&mut g_rs, 2 * h, &cuts))
                .enumerate()
                .for_each(|(c, (gc, grs))| {
                    let first = p + 1 == cfg.pstep;
                    receiver_nodes(span(edges, &cuts, c, h), &g_agg, passed, first, gc, grs)
                });
            // Senders: their term.
            split_rows(&mut g_rs, 2 * h, &cuts)
                .into_par_iter()
                .enumerate()
                .for_each(|(c, grs)| sender_nodes(span(edges, &cuts, c, h), &g_agg, passed, grs));
            g_effect = chain_backward(
                &[(&w.relation_effects, false)],
                if p == 0 {
                    tape.node_act.last().expect("node encoder layers")
                } else {
                    &tape.effect_out[p - 1]
                },
                Taped::Outputs(&[&[]]),
                rows,
                &g_rs,
                &mut one(&mut grads, |g| &mut g.relation_effects),
                true,
            );
        }
        // The particle code and the node encoder.
        let particle = tape.node_act.last().expect("node encoder layers");
        let dx = chain_backward(
            &[(&w.particle_code, false)],
            particle,
            Taped::Outputs(&[&[]]),
            rows,
            &g_particle_code,
            &mut one(&mut grads, |g| &mut g.particle_code),
            true,
        );
        g_effect.iter_mut().zip(&dx).for_each(|(a, d)| *a += d);
        let acts: Vec<&[f32]> = tape.node_act.iter().map(|a| a.as_slice()).collect();
        let mut layer_grads: Vec<&mut HostLinear> = grads
            .as_deref_mut()
            .map_or_else(Vec::new, |g| g.node_encoder.iter_mut().collect());
        let g_node_in = chain_backward(
            &links(&w.node_encoder, true),
            &tape.node_in,
            Taped::Outputs(&acts),
            rows,
            &g_effect,
            &mut layer_grads,
            inputs,
        );

        // The relation encoder and codes.
        let acts: Vec<&[f32]> = tape.rel_act.iter().map(|a| a.as_slice()).collect();
        let masks: Vec<&[u8]> = tape.rel_masks.iter().map(|m| m.as_slice()).collect();
        let mut layer_grads: Vec<&mut HostLinear> = grads.map_or_else(Vec::new, |g| {
            g.relation_encoder
                .iter_mut()
                .chain(std::iter::once(&mut g.relation_code))
                .collect()
        });
        let g_rel_in = chain_backward(
            &self.relation_links(),
            &tape.rel_in,
            if tape.inputs_only {
                Taped::Masks(&masks)
            } else {
                Taped::Outputs(&acts)
            },
            e,
            &g_code,
            &mut layer_grads,
            inputs,
        );
        recycle([g_code]);
        if !inputs {
            return out;
        }

        // Inputs: floor proximity and history from the node inputs; offsets and lengths to the
        // positions of both ends of each relation.
        let mut g_positions = vec![[0.0f32; 3]; rows];
        let ni = cfg.node_inputs();
        out.history = vec![0.0; rows * his];
        for (r, gr) in g_node_in.chunks_exact(ni).enumerate() {
            let floor = 1.0 - tape.positions[r][2] / cfg.neighbor_radius;
            if (0.0..=1.0).contains(&floor) {
                g_positions[r][2] -= gr[2] / cfg.neighbor_radius;
            }
            out.history[r * his..(r + 1) * his].copy_from_slice(&gr[3..]);
        }
        let radius = cfg.neighbor_radius;
        let g_offset: Vec<[f32; 3]> = g_rel_in
            .par_chunks_exact(6)
            .zip(tape.rel_in.par_chunks_exact(6))
            .map(|(g, x)| [0, 1, 2].map(|a| (g[2 + a] + g[5] * x[2 + a] / x[5]) / radius))
            .collect();
        for (node, gp) in g_positions.iter_mut().enumerate() {
            for d in &g_offset[edges.received(node)] {
                gp.iter_mut().zip(d).for_each(|(g, d)| *g += d);
            }
            for &k in edges.sent(node) {
                let d = &g_offset[k as usize];
                gp.iter_mut().zip(d).for_each(|(g, d)| *g -= d);
            }
        }
        out.tool = Vec::with_capacity(rows - b * n);
        for gi in 0..b {
            for i in 0..n {
                let gp = g_positions[gi * v + i];
                out.object[gi * n + i]
                    .iter_mut()
                    .zip(gp)
                    .for_each(|(o, g)| *o += g);
            }
            out.tool
                .extend_from_slice(&g_positions[gi * v + n..(gi + 1) * v]);
        }
        out
    }
}
