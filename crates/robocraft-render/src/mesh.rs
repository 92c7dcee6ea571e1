//! Triangle meshes with vertex normals: the object's surface and the fingers.

use nalgebra::Vector3;
use robocraft_geom::ColliderShape;

/// An indexed triangle mesh, world frame, m, with unit vertex normals for shading.
#[derive(Clone, Debug, Default)]
pub struct Mesh {
    /// Vertex positions.
    pub positions: Vec<[f32; 3]>,
    /// Unit normals, one per vertex.
    pub normals: Vec<[f32; 3]>,
    /// Vertex indices, three per triangle.
    pub triangles: Vec<[u32; 3]>,
}

impl Mesh {
    /// Empties the mesh, keeping its buffers.
    pub fn clear(&mut self) {
        self.positions.clear();
        self.normals.clear();
        self.triangles.clear();
    }

    fn push_vertex(&mut self, p: Vector3<f32>, n: Vector3<f32>) -> u32 {
        self.positions.push(p.into());
        self.normals.push(n.into());
        (self.positions.len() - 1) as u32
    }
}

/// Segments around a finger's circumference.
const AROUND: usize = 48;
/// Rings on each hemispherical cap of a capsule.
const CAP_RINGS: usize = 8;

/// Two unit vectors perpendicular to `axis` and to each other.
fn frame(axis: &Vector3<f32>) -> (Vector3<f32>, Vector3<f32>) {
    let helper = if axis.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let u = axis.cross(&helper).normalize();
    (u, axis.cross(&u))
}

/// Appends a finger's surface: a cylinder with flat caps or a capsule.
pub fn append_finger(mesh: &mut Mesh, shape: &ColliderShape) {
    match shape {
        ColliderShape::Cylinder(c) => append_cylinder(mesh, c.a, c.b, c.radius),
        ColliderShape::Capsule(c) => append_capsule(mesh, c.a, c.b, c.radius),
    }
}

fn append_cylinder(mesh: &mut Mesh, a: Vector3<f32>, b: Vector3<f32>, r: f32) {
    let axis = (b - a).normalize();
    let (u, v) = frame(&axis);
    let ring = |t: usize| {
        let phi = std::f32::consts::TAU * t as f32 / AROUND as f32;
        u * phi.cos() + v * phi.sin()
    };
    // Side: its own vertices, normals radial.
    let base = mesh.positions.len() as u32;
    for t in 0..AROUND {
        let n = ring(t);
        mesh.push_vertex(a + n * r, n);
        mesh.push_vertex(b + n * r, n);
    }
    for t in 0..AROUND as u32 {
        let (i, j) = (base + 2 * t, base + 2 * ((t + 1) % AROUND as u32));
        mesh.triangles.push([i, j, i + 1]);
        mesh.triangles.push([i + 1, j, j + 1]);
    }
    // Caps: fans with flat normals.
    for (center, n) in [(a, -axis), (b, axis)] {
        let c = mesh.push_vertex(center, n);
        let first = mesh.positions.len() as u32;
        for t in 0..AROUND {
            mesh.push_vertex(center + ring(t) * r, n);
        }
        for t in 0..AROUND as u32 {
            mesh.triangles
                .push([c, first + t, first + (t + 1) % AROUND as u32]);
        }
    }
}

fn append_capsule(mesh: &mut Mesh, a: Vector3<f32>, b: Vector3<f32>, r: f32) {
    let axis = (b - a).normalize();
    let (u, v) = frame(&axis);
    // Rings from the pole below `a` to the pole above `b`: latitudes −90°..0° at `a`, 0°..90° at `b`.
    let mut rings: Vec<(Vector3<f32>, f32)> = Vec::new();
    for k in 0..=CAP_RINGS {
        rings.push((
            a,
            -std::f32::consts::FRAC_PI_2 * (1.0 - k as f32 / CAP_RINGS as f32),
        ));
    }
    for k in 0..=CAP_RINGS {
        rings.push((b, std::f32::consts::FRAC_PI_2 * k as f32 / CAP_RINGS as f32));
    }
    let base = mesh.positions.len() as u32;
    for (center, lat) in &rings {
        for t in 0..AROUND {
            let phi = std::f32::consts::TAU * t as f32 / AROUND as f32;
            let n = (u * phi.cos() + v * phi.sin()) * lat.cos() + axis * lat.sin();
            mesh.push_vertex(center + n * r, n);
        }
    }
    let w = AROUND as u32;
    for k in 0..(rings.len() as u32 - 1) {
        for t in 0..w {
            let i = base + k * w + t;
            let j = base + k * w + (t + 1) % w;
            mesh.triangles.push([i, j, i + w]);
            mesh.triangles.push([i + w, j, j + w]);
        }
    }
}
