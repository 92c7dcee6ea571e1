//! Relations between particles, rebuilt at every step from the positions.

use crate::config::GnnConfig;

/// Kinds of relation, the one-hot columns of a relation's input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RelationKind {
    /// Object particle to object particle.
    ObjectObject = 0,
    /// Tool particle to object particle.
    ToolObject = 1,
}

/// The relations of a batch of graphs, nodes numbered across the batch: graph `b`'s object
/// particles are `b·(N+M) .. b·(N+M)+N`, its tool particles the `M` after them.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Relations {
    /// Receiving node of each relation (always an object particle).
    pub receivers: Vec<i64>,
    /// Sending node of each relation.
    pub senders: Vec<i64>,
    /// Kind of each relation.
    pub kinds: Vec<RelationKind>,
    /// Per graph: whether any tool particle relates to an object particle.
    pub contact: Vec<bool>,
}

impl Relations {
    /// Relations in all.
    pub fn len(&self) -> usize {
        self.receivers.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.receivers.is_empty()
    }
}

/// Appends the relations of one graph: object pairs closer than `neighbor_radius` (both
/// directions, no self-loops) and tool→object pairs closer than `tool_radius`.
///
/// `object` and `tool` are positions in m; `offset` is the graph's first node number.
pub fn build_relations(
    config: &GnnConfig,
    object: &[[f32; 3]],
    tool: &[[f32; 3]],
    offset: usize,
    out: &mut Relations,
) {
    let r2 = config.neighbor_radius * config.neighbor_radius;
    let t2 = config.tool_radius * config.tool_radius;
    let n = object.len();
    // A scan over all pairs: at 300 particles it is cheaper than building a tree.
    for (i, p) in object.iter().enumerate() {
        for (j, q) in object.iter().enumerate().skip(i + 1) {
            if dist2(p, q) < r2 {
                for (r, s) in [(i, j), (j, i)] {
                    out.receivers.push((offset + r) as i64);
                    out.senders.push((offset + s) as i64);
                    out.kinds.push(RelationKind::ObjectObject);
                }
            }
        }
    }
    let mut contact = false;
    for (k, q) in tool.iter().enumerate() {
        for (i, p) in object.iter().enumerate() {
            if dist2(p, q) < t2 {
                out.receivers.push((offset + i) as i64);
                out.senders.push((offset + n + k) as i64);
                out.kinds.push(RelationKind::ToolObject);
                contact = true;
            }
        }
    }
    out.contact.push(contact);
}

#[inline]
fn dist2(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
}

/// Mean relations received per object particle, by kind, over a set of graphs: how the radii
/// translate into neighbourhood sizes.
pub fn mean_degree(relations: &Relations, object_particles: usize) -> (f64, f64) {
    let graphs = relations.contact.len().max(1);
    let per = (graphs * object_particles).max(1) as f64;
    let oo = relations
        .kinds
        .iter()
        .filter(|k| **k == RelationKind::ObjectObject)
        .count();
    (oo as f64 / per, (relations.len() - oo) as f64 / per)
}
