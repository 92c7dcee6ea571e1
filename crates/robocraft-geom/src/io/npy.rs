//! NumPy `.npy` files of floating-point arrays, through `npyz`.
//!
//! Reads `float32` and `float64` in either byte order and either memory order; writes
//! little-endian `float32` in C order, which is what DESIGN.md's files are.

use std::path::Path;

use npyz::{DType, NpyFile, NpyHeader, Order, WriterBuilder};

use crate::error::{GeomError, Result};
use crate::io::atomic::write_atomic;

/// A dense float array read from or written to `.npy`, in C (row-major) order.
#[derive(Clone, Debug, PartialEq)]
pub struct NpyArray {
    /// The array's shape, outermost axis first.
    pub shape: Vec<usize>,
    /// `shape.iter().product()` values, last axis fastest.
    pub data: Vec<f32>,
}

/// Reads a `.npy` file of `float32` or `float64` values; `float64` is rounded to `f32`.
pub fn read_npy(path: &Path) -> Result<NpyArray> {
    let bytes = std::fs::read(path).map_err(|e| GeomError::io(path, e))?;
    parse_npy(&bytes).map_err(|reason| GeomError::format(path, reason))
}

/// Writes `data` with `shape` as a little-endian `float32` `.npy` file, atomically.
pub fn write_npy(path: &Path, shape: &[usize], data: &[f32]) -> Result<()> {
    let bytes = encode_npy(shape, data).map_err(|reason| GeomError::format(path, reason))?;
    write_atomic(path, &bytes)
}

/// Encodes a C-order little-endian `float32` array as `.npy` bytes; a shape that does not hold
/// `data.len()` values is an error.
pub fn encode_npy(shape: &[usize], data: &[f32]) -> std::result::Result<Vec<u8>, String> {
    let count: usize = shape.iter().product();
    if count != data.len() {
        return Err(format!(
            "shape {shape:?} holds {count} values but {} were given",
            data.len()
        ));
    }
    let shape: Vec<u64> = shape.iter().map(|&s| s as u64).collect();
    let mut out = Vec::with_capacity(128 + 4 * data.len());
    let dtype = DType::Plain("<f4".parse().map_err(|e| format!("{e}"))?);
    npyz::WriteOptions::new()
        .dtype(dtype)
        .shape(&shape)
        .writer(&mut out)
        .begin_nd()
        .and_then(|mut w| {
            w.extend(data.iter().copied())?;
            w.finish()
        })
        .map_err(|e| format!("encoding .npy: {e}"))?;
    Ok(out)
}

/// Parses `.npy` bytes; the error says what is wrong, the caller adds the file name.
pub fn parse_npy(bytes: &[u8]) -> std::result::Result<NpyArray, String> {
    let mut payload = bytes;
    let header = NpyHeader::from_reader(&mut payload).map_err(|e| match e.kind() {
        std::io::ErrorKind::UnexpectedEof => "truncated .npy header".to_string(),
        _ => format!("not a valid .npy file: {e}"),
    })?;
    let shape: Vec<usize> = header.shape().iter().map(|&s| s as usize).collect();
    let count = shape
        .iter()
        .try_fold(1usize, |acc, &s| acc.checked_mul(s))
        .ok_or("the .npy shape overflows")?;
    let descr = match header.dtype() {
        DType::Plain(ty) => ty.to_string(),
        other => {
            return Err(format!(
                "dtype {} is not a plain float array",
                other.descr()
            ))
        }
    };
    let width = match descr.as_str() {
        "<f4" | ">f4" | "|f4" | "=f4" => 4,
        "<f8" | ">f8" | "|f8" | "=f8" => 8,
        other => {
            return Err(format!(
                "dtype {other} is not supported; expected float32 or float64"
            ))
        }
    };
    if payload.len() < count * width {
        return Err(format!(
            "truncated: shape {shape:?} needs {} data bytes, the file has {}",
            count * width,
            payload.len()
        ));
    }
    let order = header.order();
    let file = NpyFile::with_header(header, payload);
    let mut data: Vec<f32> = if width == 4 {
        file.into_vec::<f32>()
    } else {
        file.into_vec::<f64>()
            .map(|v| v.into_iter().map(|x| x as f32).collect())
    }
    .map_err(|e| format!("reading the .npy data: {e}"))?;
    if order == Order::Fortran && shape.len() > 1 {
        data = fortran_to_c(&data, &shape);
    }
    Ok(NpyArray { shape, data })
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
        let mut out = b"\x93NUMPY".to_vec();
        out.extend_from_slice(&[1, 0]);
        out.extend_from_slice(&(h.len() as u16).to_le_bytes());
        out.extend_from_slice(h.as_bytes());
        out.extend_from_slice(payload);
        out
    }

    #[test]
    fn round_trip_keeps_shape_and_values() {
        let data: Vec<f32> = (0..24).map(|i| i as f32 * 0.5 - 3.0).collect();
        let bytes = encode_npy(&[2, 4, 3], &data).unwrap();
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
        assert!(encode_npy(&[2, 2], &[0.0; 3])
            .unwrap_err()
            .contains("holds 4"));
    }
}
