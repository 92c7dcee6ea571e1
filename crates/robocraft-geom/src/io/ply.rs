//! Stanford `.ply` point clouds: ASCII and binary little-endian, x y z with optional colour
//! (`red green blue`) and normals (`nx ny nz`). Other elements (faces) are skipped on reading.

use std::path::Path;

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

#[derive(Clone, Copy, Debug, PartialEq)]
enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> Option<Scalar> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }

    fn read(self, b: &[u8], big: bool) -> f64 {
        macro_rules! num {
            ($t:ty, $n:expr) => {{
                let a: [u8; $n] = b[..$n].try_into().expect("sized");
                (if big {
                    <$t>::from_be_bytes(a)
                } else {
                    <$t>::from_le_bytes(a)
                }) as f64
            }};
        }
        match self {
            Scalar::I8 => b[0] as i8 as f64,
            Scalar::U8 => b[0] as f64,
            Scalar::I16 => num!(i16, 2),
            Scalar::U16 => num!(u16, 2),
            Scalar::I32 => num!(i32, 4),
            Scalar::U32 => num!(u32, 4),
            Scalar::F32 => num!(f32, 4),
            Scalar::F64 => num!(f64, 8),
        }
    }
}

#[derive(Debug)]
enum Property {
    Scalar(String, Scalar),
    List(Scalar, Scalar),
}

#[derive(Debug)]
struct Element {
    name: String,
    count: usize,
    properties: Vec<Property>,
}

#[derive(Clone, Copy, PartialEq)]
enum Format {
    Ascii,
    Binary { big: bool },
}

/// Reads a `.ply` point cloud (the `vertex` element).
pub fn read_ply(path: &Path) -> Result<PlyCloud> {
    let bytes = std::fs::read(path).map_err(|e| GeomError::io(path, e))?;
    parse_ply(&bytes).map_err(|reason| GeomError::format(path, reason))
}

/// Writes a `.ply` point cloud, atomically.
pub fn write_ply(path: &Path, cloud: &PlyCloud, encoding: PlyEncoding) -> Result<()> {
    let n = cloud.points.len();
    if cloud.colors.as_ref().is_some_and(|c| c.len() != n)
        || cloud.normals.as_ref().is_some_and(|c| c.len() != n)
    {
        return Err(GeomError::format(
            path,
            "colours or normals do not match the point count",
        ));
    }
    write_atomic(path, &encode_ply(cloud, encoding))
}

/// Encodes a cloud as `.ply` bytes.
pub fn encode_ply(cloud: &PlyCloud, encoding: PlyEncoding) -> Vec<u8> {
    let mut header = String::from("ply\n");
    header.push_str(match encoding {
        PlyEncoding::Ascii => "format ascii 1.0\n",
        PlyEncoding::BinaryLittleEndian => "format binary_little_endian 1.0\n",
    });
    header.push_str("comment written by robocraft (metres, world frame)\n");
    header.push_str(&format!("element vertex {}\n", cloud.points.len()));
    header.push_str("property float x\nproperty float y\nproperty float z\n");
    if cloud.normals.is_some() {
        header.push_str("property float nx\nproperty float ny\nproperty float nz\n");
    }
    if cloud.colors.is_some() {
        header.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
    }
    header.push_str("end_header\n");
    let mut out = header.into_bytes();
    for (i, p) in cloud.points.iter().enumerate() {
        let normal = cloud.normals.as_ref().map(|n| n[i]);
        let color = cloud.colors.as_ref().map(|c| c[i]);
        match encoding {
            PlyEncoding::Ascii => {
                // `{}` prints the shortest text that reads back to the same f32.
                let mut line = format!("{} {} {}", p[0], p[1], p[2]);
                if let Some(n) = normal {
                    line.push_str(&format!(" {} {} {}", n[0], n[1], n[2]));
                }
                if let Some(c) = color {
                    line.push_str(&format!(" {} {} {}", c[0], c[1], c[2]));
                }
                line.push('\n');
                out.extend_from_slice(line.as_bytes());
            }
            PlyEncoding::BinaryLittleEndian => {
                for v in p {
                    out.extend_from_slice(&v.to_le_bytes());
                }
                if let Some(n) = normal {
                    for v in n {
                        out.extend_from_slice(&v.to_le_bytes());
                    }
                }
                if let Some(c) = color {
                    out.extend_from_slice(&c);
                }
            }
        }
    }
    out
}

/// Parses `.ply` bytes; the error says what is wrong, the caller adds the file name.
pub fn parse_ply(bytes: &[u8]) -> std::result::Result<PlyCloud, String> {
    let end = find_subslice(bytes, b"end_header").ok_or("not a .ply file: no end_header")?;
    let mut body_start = end + b"end_header".len();
    if bytes.get(body_start) == Some(&b'\r') {
        body_start += 1;
    }
    if bytes.get(body_start) == Some(&b'\n') {
        body_start += 1;
    }
    let header = std::str::from_utf8(&bytes[..end]).map_err(|_| "the .ply header is not text")?;
    let mut lines = header.lines().map(str::trim);
    if lines.next() != Some("ply") {
        return Err("not a .ply file: it does not start with 'ply'".into());
    }
    let mut format = None;
    let mut elements: Vec<Element> = Vec::new();
    for line in lines {
        let words: Vec<&str> = line.split_whitespace().collect();
        match words.as_slice() {
            ["format", "ascii", _] => format = Some(Format::Ascii),
            ["format", "binary_little_endian", _] => format = Some(Format::Binary { big: false }),
            ["format", "binary_big_endian", _] => format = Some(Format::Binary { big: true }),
            ["format", ..] => return Err(format!("unknown .ply format line '{line}'")),
            ["element", name, count] => elements.push(Element {
                name: name.to_string(),
                count: count
                    .parse()
                    .map_err(|_| format!("bad element count in '{line}'"))?,
                properties: Vec::new(),
            }),
            ["property", "list", count_type, item_type, _name] => {
                let element = elements.last_mut().ok_or("property before any element")?;
                let c =
                    Scalar::parse(count_type).ok_or_else(|| format!("unknown type in '{line}'"))?;
                let i =
                    Scalar::parse(item_type).ok_or_else(|| format!("unknown type in '{line}'"))?;
                element.properties.push(Property::List(c, i));
            }
            ["property", ty, name] => {
                let element = elements.last_mut().ok_or("property before any element")?;
                let s = Scalar::parse(ty).ok_or_else(|| format!("unknown type in '{line}'"))?;
                element
                    .properties
                    .push(Property::Scalar(name.to_string(), s));
            }
            ["comment", ..] | ["obj_info", ..] | [] => {}
            _ => return Err(format!("unexpected .ply header line '{line}'")),
        }
    }
    let format = format.ok_or("the .ply header has no format line")?;
    let vertex_at = elements
        .iter()
        .position(|e| e.name == "vertex")
        .ok_or("the .ply file has no vertex element")?;
    let vertex = &elements[vertex_at];
    let column = |name: &str| {
        vertex
            .properties
            .iter()
            .position(|p| matches!(p, Property::Scalar(n, _) if n == name))
    };
    let xyz = [column("x"), column("y"), column("z")];
    let [Some(cx), Some(cy), Some(cz)] = xyz else {
        return Err("the vertex element lacks x, y or z".into());
    };
    let normal_cols = [column("nx"), column("ny"), column("nz")];
    let color_cols = [column("red"), column("green"), column("blue")];
    let has_normals = normal_cols.iter().all(Option::is_some);
    let has_colors = color_cols.iter().all(Option::is_some);

    let mut reader = BodyReader::new(&bytes[body_start..], format);
    for element in &elements[..vertex_at] {
        for _ in 0..element.count {
            reader.skip_row(&element.properties)?;
        }
    }
    let n = vertex.count;
    let mut points = Vec::with_capacity(n);
    let mut normals = Vec::with_capacity(if has_normals { n } else { 0 });
    let mut colors = Vec::with_capacity(if has_colors { n } else { 0 });
    let mut row = Vec::with_capacity(vertex.properties.len());
    for i in 0..n {
        row.clear();
        reader
            .read_row(&vertex.properties, &mut row)
            .map_err(|e| format!("vertex {i}: {e}"))?;
        points.push([row[cx] as f32, row[cy] as f32, row[cz] as f32]);
        if has_normals {
            normals.push(normal_cols.map(|c| row[c.expect("checked")] as f32));
        }
        if has_colors {
            colors.push(color_cols.map(|c| {
                let v = row[c.expect("checked")];
                // Colours stored as floats are in [0, 1].
                let v = if matches!(
                    vertex.properties[c.expect("checked")],
                    Property::Scalar(_, Scalar::F32 | Scalar::F64)
                ) {
                    v * 255.0
                } else {
                    v
                };
                v.round().clamp(0.0, 255.0) as u8
            }));
        }
    }
    Ok(PlyCloud {
        points: Points::new(points),
        colors: has_colors.then_some(colors),
        normals: has_normals.then_some(normals),
    })
}

struct BodyReader<'a> {
    bytes: &'a [u8],
    at: usize,
    format: Format,
}

impl<'a> BodyReader<'a> {
    fn new(bytes: &'a [u8], format: Format) -> Self {
        BodyReader {
            bytes,
            at: 0,
            format,
        }
    }

    fn next_line(&mut self) -> std::result::Result<&'a str, String> {
        loop {
            if self.at >= self.bytes.len() {
                return Err("truncated: the file ends before all elements are read".into());
            }
            let rest = &self.bytes[self.at..];
            let len = rest.iter().position(|&b| b == b'\n').unwrap_or(rest.len());
            self.at += len + 1;
            let line = std::str::from_utf8(&rest[..len]).map_err(|_| "non-text ASCII body")?;
            if !line.trim().is_empty() {
                return Ok(line);
            }
        }
    }

    fn scalar(&mut self, s: Scalar, big: bool) -> std::result::Result<f64, String> {
        let size = s.size();
        if self.at + size > self.bytes.len() {
            return Err("truncated: the file ends before all elements are read".into());
        }
        let v = s.read(&self.bytes[self.at..], big);
        self.at += size;
        Ok(v)
    }

    fn read_row(
        &mut self,
        props: &[Property],
        row: &mut Vec<f64>,
    ) -> std::result::Result<(), String> {
        match self.format {
            Format::Ascii => {
                let line = self.next_line()?;
                let mut words = line.split_whitespace();
                for p in props {
                    let mut next = || -> std::result::Result<f64, String> {
                        let w = words.next().ok_or("too few values on a line")?;
                        w.parse::<f64>()
                            .map_err(|_| format!("'{w}' is not a number"))
                    };
                    match p {
                        Property::Scalar(..) => row.push(next()?),
                        Property::List(..) => {
                            let count = next()? as usize;
                            for _ in 0..count {
                                next()?;
                            }
                            row.push(f64::NAN);
                        }
                    }
                }
            }
            Format::Binary { big } => {
                for p in props {
                    match p {
                        Property::Scalar(_, s) => {
                            let v = self.scalar(*s, big)?;
                            row.push(v);
                        }
                        Property::List(c, item) => {
                            let count = self.scalar(*c, big)? as usize;
                            let skip = count * item.size();
                            if self.at + skip > self.bytes.len() {
                                return Err("truncated list property".into());
                            }
                            self.at += skip;
                            row.push(f64::NAN);
                        }
                    }
                }
            }
        }
        Ok(())
    }

    fn skip_row(&mut self, props: &[Property]) -> std::result::Result<(), String> {
        let mut scratch = Vec::new();
        self.read_row(props, &mut scratch)
    }
}

fn find_subslice(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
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
            let back = parse_ply(&encode_ply(&cloud(), enc)).unwrap();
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
        let mut bytes = encode_ply(&cloud(), PlyEncoding::BinaryLittleEndian);
        bytes.truncate(bytes.len() - 5);
        assert!(parse_ply(&bytes).unwrap_err().contains("truncated"));
    }
}
