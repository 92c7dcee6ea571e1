//! The OMG CDR encoding ROS 2 serialises its messages with: a 4-byte encapsulation header
//! (little- or big-endian plain CDR), then each primitive aligned to its size from the end of
//! that header, strings as a length (with the terminating NUL) and bytes, sequences as a
//! length and elements.

/// Decoding failed: the buffer ends early or holds something no message has.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct CdrError(pub String);

/// Reads CDR primitives from a message's bytes.
pub struct CdrReader<'a> {
    buf: &'a [u8],
    pos: usize,
    little: bool,
}

impl<'a> CdrReader<'a> {
    /// A reader over `buf`, checking its encapsulation header.
    pub fn new(buf: &'a [u8]) -> Result<CdrReader<'a>, CdrError> {
        if buf.len() < 4 {
            return Err(CdrError(format!(
                "{} bytes: shorter than the CDR encapsulation header",
                buf.len()
            )));
        }
        let little = match (buf[0], buf[1]) {
            (0, 1) => true,
            (0, 0) => false,
            (a, b) => {
                return Err(CdrError(format!(
                    "encapsulation {a:#04x}{b:02x} is not plain CDR"
                )))
            }
        };
        Ok(CdrReader {
            buf: &buf[4..],
            pos: 0,
            little,
        })
    }

    fn take(&mut self, n: usize, align: usize) -> Result<&'a [u8], CdrError> {
        let start = self.pos.div_ceil(align) * align;
        let end = start
            .checked_add(n)
            .filter(|&e| e <= self.buf.len())
            .ok_or_else(|| {
                CdrError(format!(
                    "ends at byte {} where {n} more bytes were expected at {start}",
                    self.buf.len()
                ))
            })?;
        self.pos = end;
        Ok(&self.buf[start..end])
    }

    fn array<const N: usize>(&mut self) -> Result<[u8; N], CdrError> {
        let b = self.take(N, N)?;
        let mut a = [0u8; N];
        a.copy_from_slice(b);
        if !self.little {
            a.reverse();
        }
        Ok(a)
    }

    /// A `uint8`/`bool`.
    pub fn u8(&mut self) -> Result<u8, CdrError> {
        Ok(self.take(1, 1)?[0])
    }

    /// A `uint32`.
    pub fn u32(&mut self) -> Result<u32, CdrError> {
        Ok(u32::from_le_bytes(self.array()?))
    }

    /// An `int32`.
    pub fn i32(&mut self) -> Result<i32, CdrError> {
        Ok(i32::from_le_bytes(self.array()?))
    }

    /// A `float64`.
    pub fn f64(&mut self) -> Result<f64, CdrError> {
        Ok(f64::from_le_bytes(self.array()?))
    }

    /// A `string`.
    pub fn string(&mut self) -> Result<String, CdrError> {
        let n = self.u32()? as usize;
        if n == 0 {
            return Ok(String::new());
        }
        let b = self.take(n, 1)?;
        let text = b.strip_suffix(&[0]).unwrap_or(b);
        String::from_utf8(text.to_vec()).map_err(|_| CdrError("a string is not UTF-8".into()))
    }

    /// A `uint8[]` sequence, borrowed.
    pub fn bytes(&mut self) -> Result<&'a [u8], CdrError> {
        let n = self.u32()? as usize;
        self.take(n, 1)
    }

    /// The length of a sequence, checked against what the buffer could hold at `min_size`
    /// bytes an element.
    pub fn len(&mut self, min_size: usize) -> Result<usize, CdrError> {
        let n = self.u32()? as usize;
        if n.saturating_mul(min_size.max(1)) > self.buf.len() - self.pos.min(self.buf.len()) {
            return Err(CdrError(format!(
                "a sequence of {n} elements cannot fit the {} bytes left",
                self.buf.len() - self.pos
            )));
        }
        Ok(n)
    }

    /// A `float64[]` sequence.
    pub fn f64s(&mut self) -> Result<Vec<f64>, CdrError> {
        let n = self.len(8)?;
        (0..n).map(|_| self.f64()).collect()
    }

    /// A `float64[N]` array.
    pub fn f64_array<const N: usize>(&mut self) -> Result<[f64; N], CdrError> {
        let mut a = [0.0; N];
        for v in &mut a {
            *v = self.f64()?;
        }
        Ok(a)
    }
}

/// Writes CDR primitives, little-endian.
pub struct CdrWriter {
    buf: Vec<u8>,
}

impl Default for CdrWriter {
    fn default() -> Self {
        CdrWriter::new()
    }
}

impl CdrWriter {
    /// An empty little-endian message.
    pub fn new() -> CdrWriter {
        CdrWriter {
            buf: vec![0, 1, 0, 0],
        }
    }

    fn align(&mut self, n: usize) {
        let pos = self.buf.len() - 4;
        let pad = pos.div_ceil(n) * n - pos;
        self.buf.extend(std::iter::repeat_n(0, pad));
    }

    /// A `uint8`/`bool`.
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }

    /// A `uint32`.
    pub fn u32(&mut self, v: u32) {
        self.align(4);
        self.buf.extend(v.to_le_bytes());
    }

    /// An `int32`.
    pub fn i32(&mut self, v: i32) {
        self.align(4);
        self.buf.extend(v.to_le_bytes());
    }

    /// A `float64`.
    pub fn f64(&mut self, v: f64) {
        self.align(8);
        self.buf.extend(v.to_le_bytes());
    }

    /// A `string`.
    pub fn string(&mut self, v: &str) {
        self.u32(v.len() as u32 + 1);
        self.buf.extend(v.as_bytes());
        self.buf.push(0);
    }

    /// A `uint8[]` sequence.
    pub fn bytes(&mut self, v: &[u8]) {
        self.u32(v.len() as u32);
        self.buf.extend(v);
    }

    /// A `float64[]` sequence.
    pub fn f64s(&mut self, v: &[f64]) {
        self.u32(v.len() as u32);
        for &x in v {
            self.f64(x);
        }
    }

    /// The message's bytes.
    pub fn finish(self) -> Vec<u8> {
        self.buf
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn primitives_round_trip_with_alignment() {
        let mut w = CdrWriter::new();
        w.u8(7);
        w.f64(-1.25);
        w.string("cam0");
        w.u32(42);
        w.bytes(&[1, 2, 3]);
        w.f64s(&[0.5, 2.0]);
        w.i32(-9);
        let bytes = w.finish();
        // After the header: u8 at 0, f64 aligned to 8.
        assert_eq!(&bytes[4 + 8..4 + 16], &(-1.25f64).to_le_bytes());
        let mut r = CdrReader::new(&bytes).unwrap();
        assert_eq!(r.u8().unwrap(), 7);
        assert_eq!(r.f64().unwrap(), -1.25);
        assert_eq!(r.string().unwrap(), "cam0");
        assert_eq!(r.u32().unwrap(), 42);
        assert_eq!(r.bytes().unwrap(), &[1, 2, 3]);
        assert_eq!(r.f64s().unwrap(), vec![0.5, 2.0]);
        assert_eq!(r.i32().unwrap(), -9);
        assert!(r.u8().is_err(), "reading past the end fails");
    }

    #[test]
    fn big_endian_and_bad_headers() {
        let mut be = vec![0, 0, 0, 0];
        be.extend(7u32.to_be_bytes());
        assert_eq!(CdrReader::new(&be).unwrap().u32().unwrap(), 7);
        assert!(CdrReader::new(&[0, 1]).is_err());
        let e = CdrReader::new(&[1, 7, 0, 0]).err().unwrap();
        assert!(e.0.contains("not plain CDR"), "{e}");
        // A sequence length larger than the buffer is refused before allocating.
        let mut w = CdrWriter::new();
        w.u32(1 << 30);
        let bytes = w.finish();
        assert!(CdrReader::new(&bytes).unwrap().f64s().is_err());
    }
}
