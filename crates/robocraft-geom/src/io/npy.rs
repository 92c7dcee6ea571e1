//! NumPy `.npy` files (format versions 1, 2 and 3) of floating-point arrays.
//!
//! Reads `float32` and `float64` in either byte order and either memory order; writes
//! little-endian `float32` in C order, which is what DESIGN.md's files are.

use std::path::Path;

use crate::error::{GeomError, Result};
use crate::io::atomic::write_atomic;

const MAGIC: &[u8] = b"\x93NUMPY";

/// A dense float array read from or written to `.npy`, in C (row-major) order.
#[derive(Clone, Debug, PartialEq)]
pub struct NpyArray {
    /// The array's shape, outermost axis first.
    pub shape: Vec<usize>,
    /// `shape.iter().product()` values, last axis fastest.
    pub data: Vec<f32>,
}

#[derive(Clone, Copy)]
enum Dtype {
    F4,
    F8,
}

/// Reads a `.npy` file of `float32` or `float64` values; `float64` is rounded to `f32`.
pub fn read_npy(path: &Path) -> Result<NpyArray> {
    let bytes = std::fs::read(path).map_err(|e| GeomError::io(path, e))?;
    parse_npy(&bytes).map_err(|reason| GeomError::format(path, reason))
}

/// Writes `data` with `shape` as a little-endian `float32` `.npy` file, atomically.
pub fn write_npy(path: &Path, shape: &[usize], data: &[f32]) -> Result<()> {
    let count: usize = shape.iter().product();
    if count != data.len() {
        return Err(GeomError::format(
            path,
            format!(
                "shape {shape:?} holds {count} values but {} were given",
                data.len()
            ),
        ));
    }
    write_atomic(path, &encode_npy(shape, data))
}

/// Encodes a C-order little-endian `float32` array as `.npy` bytes (format version 1.0).
pub fn encode_npy(shape: &[usize], data: &[f32]) -> Vec<u8> {
    let shape_text = match shape {
        [n] => format!("({n},)"),
        _ => format!(
            "({})",
            shape
                .iter()
                .map(|s| s.to_string())
                .collect::<Vec<_>>()
                .join(", ")
        ),
    };
    let mut header = format!("{{'descr': '<f4', 'fortran_order': False, 'shape': {shape_text}, }}");
    // Pad so that the data starts on a 64-byte boundary, as NumPy does.
    let unpadded = MAGIC.len() + 2 + 2 + header.len() + 1;
    header.push_str(&" ".repeat((64 - unpadded % 64) % 64));
    header.push('\n');
    let mut out = Vec::with_capacity(MAGIC.len() + 4 + header.len() + 4 * data.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&[1, 0]);
    out.extend_from_slice(&(header.len() as u16).to_le_bytes());
    out.extend_from_slice(header.as_bytes());
    for v in data {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out
}

/// Parses `.npy` bytes; the error says what is wrong, the caller adds the file name.
pub fn parse_npy(bytes: &[u8]) -> std::result::Result<NpyArray, String> {
    if bytes.len() < 10 || &bytes[..6] != MAGIC {
        return Err("not a .npy file (bad magic bytes)".into());
    }
    let major = bytes[6];
    let (header_len, header_start) = match major {
        1 => (u16::from_le_bytes([bytes[8], bytes[9]]) as usize, 10),
        2 | 3 => {
            if bytes.len() < 12 {
                return Err("truncated .npy header".into());
            }
            (
                u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]) as usize,
                12,
            )
        }
        v => return Err(format!("unsupported .npy format version {v}")),
    };
    let data_start = header_start + header_len;
    if bytes.len() < data_start {
        return Err("truncated .npy header".into());
    }
    let header = std::str::from_utf8(&bytes[header_start..data_start])
        .map_err(|_| "the .npy header is not text".to_string())?;
    let descr = dict_value(header, "descr").ok_or("the .npy header has no 'descr'")?;
    let descr = descr.trim_matches(|c| c == '\'' || c == '"');
    let (dtype, little) = match descr {
        "<f4" | "=f4" | "|f4" => (Dtype::F4, true),
        ">f4" => (Dtype::F4, false),
        "<f8" | "=f8" | "|f8" => (Dtype::F8, true),
        ">f8" => (Dtype::F8, false),
        other => {
            return Err(format!(
                "dtype {other} is not supported; expected float32 or float64"
            ))
        }
    };
    let fortran = match dict_value(header, "fortran_order").map(str::trim) {
        Some("False") => false,
        Some("True") => true,
        _ => return Err("the .npy header has no valid 'fortran_order'".into()),
    };
    let shape_text = dict_value(header, "shape").ok_or("the .npy header has no 'shape'")?;
    let shape = parse_shape(shape_text)?;
    let count = shape
        .iter()
        .try_fold(1usize, |acc, &s| acc.checked_mul(s))
        .ok_or("the .npy shape overflows")?;
    let width = match dtype {
        Dtype::F4 => 4,
        Dtype::F8 => 8,
    };
    let payload = &bytes[data_start..];
    if payload.len() < count * width {
        return Err(format!(
            "truncated: shape {shape:?} needs {} data bytes, the file has {}",
            count * width,
            payload.len()
        ));
    }
    let mut data: Vec<f32> = match dtype {
        Dtype::F4 => payload[..count * 4]
            .chunks_exact(4)
            .map(|c| {
                let b = [c[0], c[1], c[2], c[3]];
                if little {
                    f32::from_le_bytes(b)
                } else {
                    f32::from_be_bytes(b)
                }
            })
            .collect(),
        Dtype::F8 => payload[..count * 8]
            .chunks_exact(8)
            .map(|c| {
                let b: [u8; 8] = c.try_into().expect("chunk of 8");
                (if little {
                    f64::from_le_bytes(b)
                } else {
                    f64::from_be_bytes(b)
                }) as f32
            })
            .collect(),
    };
    if fortran && shape.len() > 1 {
        data = fortran_to_c(&data, &shape);
    }
    Ok(NpyArray { shape, data })
}

/// Finds `'key': value` in the header dictionary and returns the raw value text.
fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let quoted = [format!("'{key}'"), format!("\"{key}\"")];
    let at = quoted
        .iter()
        .find_map(|q| header.find(q.as_str()).map(|i| i + q.len()))?;
    let rest = header[at..].trim_start().strip_prefix(':')?.trim_start();
    let end = if rest.starts_with('(') {
        rest.find(')')? + 1
    } else {
        rest.find([',', '}']).unwrap_or(rest.len())
    };
    Some(&rest[..end])
}

fn parse_shape(text: &str) -> std::result::Result<Vec<usize>, String> {
    let inner = text
        .trim()
        .strip_prefix('(')
        .and_then(|t| t.strip_suffix(')'))
        .ok_or_else(|| format!("bad shape {text}"))?;
    inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<usize>().map_err(|_| format!("bad shape {text}")))
        .collect()
}

fn fortran_to_c(data: &[f32], shape: &[usize]) -> Vec<f32> {
    let mut out = vec![0.0; data.len()];
    let mut index = vec![0usize; shape.len()];
    for value in data {
        // `index` walks the array in Fortran order (first axis fastest).
        let mut c_offset = 0;
        for (axis, &i) in index.iter().enumerate() {
            c_offset = c_offset * shape[axis] + i;
        }
        out[c_offset] = *value;
        for (axis, i) in index.iter_mut().enumerate() {
            *i += 1;
            if *i < shape[axis] {
                break;
            }
            *i = 0;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header_bytes(descr: &str, fortran: bool, shape: &str, payload: &[u8]) -> Vec<u8> {
        let mut h = format!(
            "{{'descr': '{descr}', 'fortran_order': {}, 'shape': {shape}, }}",
            if fortran { "True" } else { "False" }
        );
        h.push('\n');
        let mut out = MAGIC.to_vec();
        out.extend_from_slice(&[1, 0]);
        out.extend_from_slice(&(h.len() as u16).to_le_bytes());
        out.extend_from_slice(h.as_bytes());
        out.extend_from_slice(payload);
        out
    }

    #[test]
    fn round_trip_keeps_shape_and_values() {
        let data: Vec<f32> = (0..24).map(|i| i as f32 * 0.5 - 3.0).collect();
        let bytes = encode_npy(&[2, 4, 3], &data);
        assert_eq!(
            (bytes.len() - 4 * data.len()) % 64,
            0,
            "header not 64-byte aligned"
        );
        let back = parse_npy(&bytes).unwrap();
        assert_eq!(back.shape, vec![2, 4, 3]);
        assert_eq!(back.data, data);
    }

    #[test]
    fn reads_float64_and_big_endian() {
        let values = [1.5f64, -2.25, 3.0e-3, 4.0, 5.0, 6.0];
        let le: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        let a = parse_npy(&header_bytes("<f8", false, "(2, 3)", &le)).unwrap();
        assert_eq!(a.data, values.map(|v| v as f32).to_vec());
        let be: Vec<u8> = values
            .iter()
            .flat_map(|v| (*v as f32).to_be_bytes())
            .collect();
        let b = parse_npy(&header_bytes(">f4", false, "(2, 3)", &be)).unwrap();
        assert_eq!(b.data, a.data);
    }

    #[test]
    fn fortran_order_is_transposed_to_c() {
        // C-order [[0,1,2],[3,4,5]] stored column-major is 0,3,1,4,2,5.
        let payload: Vec<u8> = [0f32, 3., 1., 4., 2., 5.]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let a = parse_npy(&header_bytes("<f4", true, "(2, 3)", &payload)).unwrap();
        assert_eq!(a.data, vec![0., 1., 2., 3., 4., 5.]);
    }

    #[test]
    fn rejects_bad_files_with_reasons() {
        assert!(parse_npy(b"hello world!").unwrap_err().contains("magic"));
        let ints = header_bytes("<i8", false, "(1, 3)", &[0; 24]);
        assert!(parse_npy(&ints).unwrap_err().contains("float32 or float64"));
        let short = header_bytes("<f4", false, "(10, 3)", &[0; 12]);
        assert!(parse_npy(&short).unwrap_err().contains("truncated"));
    }
}
