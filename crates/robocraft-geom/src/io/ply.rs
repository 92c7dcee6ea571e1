//! Stanford `.ply` point clouds through `ply-rs-bw`: ASCII and binary, x y z with optional
//! colour (`red green blue`) and normals (`nx ny nz`). Other elements (faces) are skipped on
//! reading.

use std::io::BufReader;
use std::path::Path;

use ply_rs_bw::parser::{Parser, Reader};
use ply_rs_bw::ply::{
    Addable, ElementDef, Encoding, Ply, Property, PropertyAccess, PropertyAccessResult,
    PropertyDef, PropertyType, ScalarType,
};
use ply_rs_bw::writer::Writer;

use crate::error::{GeomError, Result};
use crate::io::atomic::write_atomic;
use crate::points::Points;

/// A cloud with the optional per-point attributes a `.ply` can hold.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PlyCloud {
    /// Positions, metres.
    pub points: Points,
    /// 8-bit RGB per point, if the file has it.
    pub colors: Option<Vec<[u8; 3]>>,
    /// Unit normals per point, if the file has them.
    pub normals: Option<Vec<[f32; 3]>>,
}

/// How a `.ply` is encoded on disk.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlyEncoding {
    /// Human-readable text.
    Ascii,
    /// Binary, little-endian (the compact default).
    BinaryLittleEndian,
}

/// One vertex as read or written: position, normal, colour (as stored, any scalar type).
#[derive(Default)]
struct Vertex {
    position: [f32; 3],
    normal: [f32; 3],
    color: [f64; 3],
}

const POSITION: [&str; 3] = ["x", "y", "z"];
const NORMAL: [&str; 3] = ["nx", "ny", "nz"];
const COLOR: [&str; 3] = ["red", "green", "blue"];

fn slot(names: &[&str; 3], key: &str) -> Option<usize> {
    names.iter().position(|n| *n == key)
}

impl PropertyAccess for Vertex {
    fn new() -> Self {
        Vertex::default()
    }

    fn set_property(&mut self, key: &str, property: Property) -> PropertyAccessResult {
        let value = match &property {
            Property::Double(v) => Some(*v),
            other => other.to_f32_lossy().map(f64::from),
        };
        let Some(value) = value else {
            return PropertyAccessResult::Ignored;
        };
        if let Some(i) = slot(&POSITION, key) {
            self.position[i] = value as f32;
        } else if let Some(i) = slot(&NORMAL, key) {
            self.normal[i] = value as f32;
        } else if let Some(i) = slot(&COLOR, key) {
            self.color[i] = value;
        } else {
            return PropertyAccessResult::Ignored;
        }
        PropertyAccessResult::Set
    }

    fn get_float(&self, key: &str) -> Option<f32> {
        slot(&POSITION, key)
            .map(|i| self.position[i])
            .or_else(|| slot(&NORMAL, key).map(|i| self.normal[i]))
    }

    fn get_uchar(&self, key: &str) -> Option<u8> {
        slot(&COLOR, key).map(|i| self.color[i] as u8)
    }
}

/// An element read only to be passed over.
struct Skipped;

impl PropertyAccess for Skipped {
    fn new() -> Self {
        Skipped
    }
}

/// Reads a `.ply` point cloud (the `vertex` element).
pub fn read_ply(path: &Path) -> Result<PlyCloud> {
    let bytes = std::fs::read(path).map_err(|e| GeomError::io(path, e))?;
    parse_ply(&bytes).map_err(|reason| GeomError::format(path, reason))
}

/// Writes a `.ply` point cloud, atomically.
pub fn write_ply(path: &Path, cloud: &PlyCloud, encoding: PlyEncoding) -> Result<()> {
    let bytes = encode_ply(cloud, encoding).map_err(|reason| GeomError::format(path, reason))?;
    write_atomic(path, &bytes)
}

/// Encodes a cloud as `.ply` bytes; colours or normals that do not match the points are an error.
pub fn encode_ply(cloud: &PlyCloud, encoding: PlyEncoding) -> std::result::Result<Vec<u8>, String> {
    let n = cloud.points.len();
    if cloud.colors.as_ref().is_some_and(|c| c.len() != n)
        || cloud.normals.as_ref().is_some_and(|c| c.len() != n)
    {
        return Err("colours or normals do not match the point count".into());
    }
    let mut ply = Ply::<Vertex>::new();
    ply.header.encoding = match encoding {
        PlyEncoding::Ascii => Encoding::Ascii,
        PlyEncoding::BinaryLittleEndian => Encoding::BinaryLittleEndian,
    };
    ply.header
        .comments
        .push("written by robocraft (metres, world frame)".into());
    let mut vertex = ElementDef::new("vertex".into());
    let mut add = |names: &[&str; 3], ty: ScalarType| {
        for name in names {
            let ty = PropertyType::Scalar(ty.clone());
            vertex
                .properties
                .add(PropertyDef::new(name.to_string(), ty));
        }
    };
    add(&POSITION, ScalarType::Float);
    if cloud.normals.is_some() {
        add(&NORMAL, ScalarType::Float);
    }
    if cloud.colors.is_some() {
        add(&COLOR, ScalarType::UChar);
    }
    vertex.count = n;
    ply.header.elements.add(vertex);
    let rows = cloud
        .points
        .iter()
        .enumerate()
        .map(|(i, p)| Vertex {
            position: *p,
            normal: cloud.normals.as_ref().map_or([0.0; 3], |v| v[i]),
            color: cloud
                .colors
                .as_ref()
                .map_or([0.0; 3], |c| c[i].map(f64::from)),
        })
        .collect();
    ply.payload.insert("vertex".into(), rows);
    let mut out = Vec::new();
    Writer::new()
        .write_ply_unchecked(&mut out, &ply)
        .map_err(|e| e.to_string())?;
    Ok(out)
}

/// `ply-rs-bw`'s message (the line, what was expected, the text there) without the grammar's
/// internal dump that follows it.
fn ply_error(e: impl std::fmt::Display) -> String {
    // The quoted line keeps its line break inside the quotes.
    let text = e.to_string().replace("\n'", "'");
    let head = text.split("\n\tError:").next().unwrap_or(&text);
    head.split('\n')
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .collect::<Vec<_>>()
        .join(" ")
}

/// Parses `.ply` bytes; the error says what is wrong, the caller adds the file name.
pub fn parse_ply(bytes: &[u8]) -> std::result::Result<PlyCloud, String> {
    let mut reader = Reader::new(BufReader::new(bytes));
    let vertex_parser = Parser::<Vertex>::new();
    let header = vertex_parser.read_header(&mut reader).map_err(ply_error)?;
    let vertex = header
        .elements
        .get("vertex")
        .ok_or("the .ply file has no vertex element")?;
    let has = |names: &[&str; 3]| names.iter().all(|n| vertex.properties.contains_key(*n));
    if !has(&POSITION) {
        return Err("the vertex element lacks x, y or z".into());
    }
    let (has_normals, has_colors) = (has(&NORMAL), has(&COLOR));
    // Colours stored as floats are in [0, 1].
    let color_scale = match vertex.properties.get("red").map(|p| &p.data_type) {
        Some(PropertyType::Scalar(ScalarType::Float | ScalarType::Double)) => 255.0,
        _ => 1.0,
    };
    let skip_parser = Parser::<Skipped>::new();
    let mut rows = Vec::new();
    for element in header.elements.values() {
        if element.name == "vertex" {
            rows = vertex_parser
                .read_payload_for_element(&mut reader, element, &header)
                .map_err(ply_error)?;
            break;
        }
        skip_parser
            .read_payload_for_element(&mut reader, element, &header)
            .map_err(ply_error)?;
    }
    Ok(PlyCloud {
        points: Points::new(rows.iter().map(|v| v.position).collect()),
        colors: has_colors.then(|| {
            rows.iter()
                .map(|v| {
                    v.color
                        .map(|c| (c * color_scale).round().clamp(0.0, 255.0) as u8)
                })
                .collect()
        }),
        normals: has_normals.then(|| rows.iter().map(|v| v.normal).collect()),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud() -> PlyCloud {
        PlyCloud {
            points: Points::new(vec![[0.1, -0.2, 0.3], [1e-4, 2.5, -3.75]]),
            colors: Some(vec![[255, 0, 7], [1, 2, 3]]),
            normals: Some(vec![[0.0, 0.0, 1.0], [0.6, 0.8, 0.0]]),
        }
    }

    #[test]
    fn both_encodings_round_trip_with_attributes() {
        for enc in [PlyEncoding::Ascii, PlyEncoding::BinaryLittleEndian] {
            let back = parse_ply(&encode_ply(&cloud(), enc).unwrap()).unwrap();
            assert_eq!(back, cloud(), "{enc:?}");
        }
    }

    #[test]
    fn reads_double_coordinates_and_skips_faces_before_vertices() {
        let text =
            "ply\nformat ascii 1.0\nelement face 1\nproperty list uchar int vertex_indices\n\
                    element vertex 2\nproperty double x\nproperty double y\nproperty double z\n\
                    property float intensity\nend_header\n3 0 1 2\n1 2 3 0.5\n4 5 6 0.25\n";
        let c = parse_ply(text.as_bytes()).unwrap();
        assert_eq!(c.points.to_flat(), vec![1., 2., 3., 4., 5., 6.]);
        assert!(c.colors.is_none() && c.normals.is_none());
    }

    #[test]
    fn truncated_binary_is_an_error() {
        let mut bytes = encode_ply(&cloud(), PlyEncoding::BinaryLittleEndian).unwrap();
        bytes.truncate(bytes.len() - 5);
        let err = parse_ply(&bytes).unwrap_err();
        assert!(err.contains("end of file"), "{err}");
        assert!(err.contains("vertex"), "{err}");
        assert!(!err.contains('\n'), "{err}");
        let text = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n\
                    property float z\nend_header\nabc 1 2\n";
        let err = parse_ply(text.as_bytes()).unwrap_err();
        assert!(
            err.starts_with("Line 8:") && err.contains("'abc 1 2'"),
            "{err}"
        );
        assert!(!err.contains("ParseError"), "{err}");
    }
}
