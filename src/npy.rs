//! NumPy `.npy` files (format 1.0/2.0/3.0): a writer for dumps that numpy reads directly, and a
//! reader for little-endian, C-order arrays of plain numbers (what `np.save` writes).

use std::io::{self, Read, Write};

/// Element types we read and write.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dtype {
    U8,
    U16,
    U32,
    I32,
    I64,
    U64,
    F32,
    F64,
}

impl Dtype {
    pub fn descr(self) -> &'static str {
        match self {
            Dtype::U8 => "|u1",
            Dtype::U16 => "<u2",
            Dtype::U32 => "<u4",
            Dtype::I32 => "<i4",
            Dtype::I64 => "<i8",
            Dtype::U64 => "<u8",
            Dtype::F32 => "<f4",
            Dtype::F64 => "<f8",
        }
    }

    pub fn size(self) -> usize {
        match self {
            Dtype::U8 => 1,
            Dtype::U16 => 2,
            Dtype::U32 | Dtype::I32 | Dtype::F32 => 4,
            Dtype::I64 | Dtype::U64 | Dtype::F64 => 8,
        }
    }

    fn from_descr(d: &str) -> Option<Dtype> {
        Some(match d {
            "|u1" | "<u1" | "|b1" => Dtype::U8,
            "<u2" => Dtype::U16,
            "<u4" => Dtype::U32,
            "<i4" => Dtype::I32,
            "<i8" => Dtype::I64,
            "<u8" => Dtype::U64,
            "<f4" => Dtype::F32,
            "<f8" => Dtype::F64,
            _ => return None,
        })
    }
}

/// Writes the header of a version 1.0 `.npy` file for a C-order array.
pub fn write_header<W: Write>(w: &mut W, dtype: Dtype, shape: &[usize]) -> io::Result<()> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_txt = match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    let mut dict = format!(
        "{{'descr': '{}', 'fortran_order': False, 'shape': {}, }}",
        dtype.descr(),
        shape_txt
    );
    // Magic (6) + version (2) + header length (2) + dict + newline, padded to 64 bytes so
    // that the data is aligned for memory mapping.
    let unpadded = 10 + dict.len() + 1;
    let pad = (64 - unpadded % 64) % 64;
    dict.extend(std::iter::repeat_n(' ', pad));
    dict.push('\n');
    w.write_all(b"\x93NUMPY\x01\x00")?;
    let len = u16::try_from(dict.len())
        .map_err(|_| io::Error::new(io::ErrorKind::InvalidInput, "npy header too long"))?;
    w.write_all(&len.to_le_bytes())?;
    w.write_all(dict.as_bytes())
}

/// Bytes taken by [`write_header_fixed`]'s header.
pub const FIXED_HEADER_LEN: usize = 128;

/// Writes a header padded to exactly [`FIXED_HEADER_LEN`] bytes, so that a streaming writer can
/// seek back and rewrite it with the final shape once the number of rows is known.
pub fn write_header_fixed<W: Write>(w: &mut W, dtype: Dtype, shape: &[usize]) -> io::Result<()> {
    let dims: Vec<String> = shape.iter().map(|d| d.to_string()).collect();
    let shape_txt = match dims.len() {
        1 => format!("({},)", dims[0]),
        _ => format!("({})", dims.join(", ")),
    };
    let mut dict = format!(
        "{{'descr': '{}', 'fortran_order': False, 'shape': {}, }}",
        dtype.descr(),
        shape_txt
    );
    let body = FIXED_HEADER_LEN - 10;
    if dict.len() + 1 > body {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            "npy shape too long",
        ));
    }
    dict.extend(std::iter::repeat_n(' ', body - 1 - dict.len()));
    dict.push('\n');
    w.write_all(b"\x93NUMPY\x01\x00")?;
    w.write_all(&(body as u16).to_le_bytes())?;
    w.write_all(dict.as_bytes())
}

/// Plain numbers that can be stored in an `.npy` file.
pub trait Element: Copy {
    const DTYPE: Dtype;
    fn write_le<W: Write>(self, w: &mut W) -> io::Result<()>;
}

macro_rules! element {
    ($t:ty, $d:expr) => {
        impl Element for $t {
            const DTYPE: Dtype = $d;
            fn write_le<W: Write>(self, w: &mut W) -> io::Result<()> {
                w.write_all(&self.to_le_bytes())
            }
        }
    };
}
element!(u8, Dtype::U8);
element!(u16, Dtype::U16);
element!(u32, Dtype::U32);
element!(i32, Dtype::I32);
element!(i64, Dtype::I64);
element!(u64, Dtype::U64);
element!(f32, Dtype::F32);
element!(f64, Dtype::F64);

/// Writes a whole array: `data.len()` must equal the product of `shape`.
pub fn write_array<W: Write, E: Element>(w: &mut W, shape: &[usize], data: &[E]) -> io::Result<()> {
    let n: usize = shape.iter().product();
    if n != data.len() {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!(
                "npy: shape {shape:?} holds {n} elements, data has {}",
                data.len()
            ),
        ));
    }
    write_header(w, E::DTYPE, shape)?;
    for &x in data {
        x.write_le(w)?;
    }
    Ok(())
}

/// An array read from an `.npy` file, its data as raw little-endian bytes.
#[derive(Debug, Clone)]
pub struct NpyArray {
    pub dtype: Dtype,
    pub shape: Vec<usize>,
    pub data: Vec<u8>,
}

#[derive(Debug, thiserror::Error)]
pub enum NpyError {
    #[error("not an npy file (bad magic)")]
    Magic,
    #[error("npy header is malformed: {0}")]
    Header(String),
    #[error("unsupported dtype {0} (need little-endian u1/u2/u4/u8/i4/i8/f4/f8)")]
    Dtype(String),
    #[error("Fortran-order arrays are not supported")]
    FortranOrder,
    #[error("data holds {got} bytes, shape {shape:?} of {dtype:?} needs {want}")]
    Size {
        got: usize,
        want: usize,
        shape: Vec<usize>,
        dtype: Dtype,
    },
    #[error("array is {got:?}, expected {want}")]
    Type { got: Dtype, want: &'static str },
}

/// The preamble's length and, from it, the header's length and where the header starts.
fn header_len(pre: &[u8; 12]) -> Result<(usize, usize), NpyError> {
    if &pre[..6] != b"\x93NUMPY" {
        return Err(NpyError::Magic);
    }
    match pre[6] {
        1 => Ok((u16::from_le_bytes([pre[8], pre[9]]) as usize, 10)),
        2 | 3 => Ok((
            u32::from_le_bytes([pre[8], pre[9], pre[10], pre[11]]) as usize,
            12,
        )),
        v => Err(NpyError::Header(format!("unknown version {v}"))),
    }
}

/// The dtype, shape and data size in bytes that a header's dict declares (size overflow is
/// an error: the header comes from a file).
fn parse_dict(header: &[u8]) -> Result<(Dtype, Vec<usize>, usize), NpyError> {
    let header = std::str::from_utf8(header).map_err(|_| NpyError::Header("not text".into()))?;
    let descr = dict_value(header, "descr").ok_or_else(|| NpyError::Header("no descr".into()))?;
    let descr = descr.trim_matches(|c| c == '\'' || c == '"');
    let dtype = Dtype::from_descr(descr).ok_or_else(|| NpyError::Dtype(descr.to_string()))?;
    let fortran = dict_value(header, "fortran_order").unwrap_or("False");
    if fortran.starts_with("True") {
        return Err(NpyError::FortranOrder);
    }
    let shape_txt =
        dict_value(header, "shape").ok_or_else(|| NpyError::Header("no shape".into()))?;
    let shape = parse_shape(shape_txt)?;
    let size = shape
        .iter()
        .try_fold(dtype.size(), |acc, &d| acc.checked_mul(d))
        .ok_or_else(|| NpyError::Header(format!("shape {shape:?} is too large")))?;
    Ok((dtype, shape, size))
}

/// Reads the header of an `.npy` stream, leaving `r` at the first data byte: the dtype, the
/// shape and the data size in bytes. For files too large to hold in memory (label dumps).
pub fn read_header<R: Read>(r: &mut R) -> Result<(Dtype, Vec<usize>, usize), NpyError> {
    let short = |_| NpyError::Magic;
    let mut pre = [0u8; 12];
    r.read_exact(&mut pre[..10]).map_err(short)?;
    if pre[6] >= 2 {
        r.read_exact(&mut pre[10..]).map_err(short)?;
    }
    let (hlen, _) = header_len(&pre)?;
    let mut header = Vec::new();
    r.take(hlen as u64)
        .read_to_end(&mut header)
        .map_err(|e| NpyError::Header(e.to_string()))?;
    if header.len() != hlen {
        return Err(NpyError::Header("header longer than file".into()));
    }
    parse_dict(&header)
}

impl NpyArray {
    /// Parses a complete `.npy` file held in memory.
    pub fn parse(bytes: &[u8]) -> Result<NpyArray, NpyError> {
        let mut pre = [0u8; 12];
        let n = bytes.len().min(12);
        pre[..n].copy_from_slice(&bytes[..n]);
        if bytes.len() < 10 {
            return Err(NpyError::Magic);
        }
        let (hlen, start) = header_len(&pre)?;
        if start > bytes.len() {
            return Err(NpyError::Magic);
        }
        let header = bytes
            .get(start..start.saturating_add(hlen))
            .ok_or_else(|| NpyError::Header("header longer than file".into()))?;
        let (dtype, shape, want) = parse_dict(header)?;
        let data = &bytes[start + hlen..];
        if data.len() != want {
            return Err(NpyError::Size {
                got: data.len(),
                want,
                shape,
                dtype,
            });
        }
        Ok(NpyArray {
            dtype,
            shape,
            data: data.to_vec(),
        })
    }

    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The values as f64, converting from any numeric dtype.
    pub fn to_f64(&self) -> Vec<f64> {
        let s = self.dtype.size();
        self.data
            .chunks_exact(s)
            .map(|c| match self.dtype {
                Dtype::U8 => c[0] as f64,
                Dtype::U16 => u16::from_le_bytes([c[0], c[1]]) as f64,
                Dtype::U32 => u32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64,
                Dtype::I32 => i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64,
                Dtype::F32 => f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64,
                Dtype::I64 => i64::from_le_bytes(c8(c)) as f64,
                Dtype::U64 => u64::from_le_bytes(c8(c)) as f64,
                Dtype::F64 => f64::from_le_bytes(c8(c)),
            })
            .collect()
    }

    /// The values as f32 (from a float or integer array).
    pub fn to_f32(&self) -> Vec<f32> {
        self.to_f64().into_iter().map(|v| v as f32).collect()
    }

    /// The values as i64, for integer arrays only.
    pub fn to_i64(&self) -> Result<Vec<i64>, NpyError> {
        if matches!(self.dtype, Dtype::F32 | Dtype::F64) {
            return Err(NpyError::Type {
                got: self.dtype,
                want: "an integer array",
            });
        }
        Ok(self.to_f64().into_iter().map(|v| v as i64).collect())
    }
}

fn c8(c: &[u8]) -> [u8; 8] {
    [c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]
}

/// The text of `'key': value` in numpy's header dict, up to the next top-level comma.
fn dict_value<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let pat_a = format!("'{key}':");
    let pat_b = format!("\"{key}\":");
    let pos = header
        .find(&pat_a)
        .map(|p| p + pat_a.len())
        .or_else(|| header.find(&pat_b).map(|p| p + pat_b.len()))?;
    let rest = header[pos..].trim_start();
    if rest.starts_with('(') {
        let end = rest.find(')')?;
        return Some(&rest[..=end]);
    }
    let end = rest.find([',', '}']).unwrap_or(rest.len());
    Some(rest[..end].trim())
}

fn parse_shape(txt: &str) -> Result<Vec<usize>, NpyError> {
    let inner = txt.trim().trim_start_matches('(').trim_end_matches(')');
    inner
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<usize>()
                .map_err(|_| NpyError::Header(format!("bad shape {txt}")))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_keeps_shape_dtype_and_values() {
        let data: Vec<f32> = (0..24).map(|i| i as f32 * 0.5 - 3.0).collect();
        let mut buf = Vec::new();
        write_array(&mut buf, &[2, 3, 4], &data).unwrap();
        assert_eq!(
            buf.len() % 64,
            (24 * 4) % 64,
            "data must start 64-byte aligned"
        );
        let a = NpyArray::parse(&buf).unwrap();
        assert_eq!(a.dtype, Dtype::F32);
        assert_eq!(a.shape, vec![2, 3, 4]);
        assert_eq!(a.to_f32(), data);
    }

    #[test]
    fn one_dimensional_shape_has_trailing_comma() {
        let mut buf = Vec::new();
        write_array(&mut buf, &[3], &[1u16, 2, 3]).unwrap();
        let text = String::from_utf8_lossy(&buf[10..]);
        assert!(text.contains("'shape': (3,)"), "{text}");
        assert_eq!(
            NpyArray::parse(&buf).unwrap().to_i64().unwrap(),
            vec![1, 2, 3]
        );
    }

    #[test]
    fn fixed_header_can_be_rewritten_in_place() {
        let mut buf = Vec::new();
        write_header_fixed(&mut buf, Dtype::F32, &[0, 2]).unwrap();
        assert_eq!(buf.len(), FIXED_HEADER_LEN);
        for v in [1.0f32, 2.0, 3.0, 4.0] {
            buf.extend_from_slice(&v.to_le_bytes());
        }
        let mut head = Vec::new();
        write_header_fixed(&mut head, Dtype::F32, &[2, 2]).unwrap();
        buf[..FIXED_HEADER_LEN].copy_from_slice(&head);
        let a = NpyArray::parse(&buf).unwrap();
        assert_eq!(a.shape, vec![2, 2]);
        assert_eq!(a.to_f32(), vec![1.0, 2.0, 3.0, 4.0]);
    }

    #[test]
    fn rejects_wrong_sizes_and_types() {
        let mut buf = Vec::new();
        write_array(&mut buf, &[4], &[1.0f64, 2.0, 3.0, 4.0]).unwrap();
        buf.truncate(buf.len() - 8);
        assert!(matches!(NpyArray::parse(&buf), Err(NpyError::Size { .. })));
        assert!(matches!(
            NpyArray::parse(b"hello world"),
            Err(NpyError::Magic)
        ));
        assert!(write_array(&mut Vec::new(), &[5], &[1u8, 2]).is_err());
    }

    #[test]
    fn a_shape_whose_size_overflows_is_an_error_not_a_panic() {
        let mut buf = Vec::new();
        let huge = usize::MAX / 2;
        write_header(&mut buf, Dtype::I32, &[huge, 3]).unwrap();
        let e = NpyArray::parse(&buf).unwrap_err().to_string();
        assert!(e.contains("too large"), "{e}");
        let e = read_header(&mut &buf[..]).unwrap_err().to_string();
        assert!(e.contains("too large"), "{e}");
    }

    #[test]
    fn read_header_stops_at_the_data() {
        let mut buf = Vec::new();
        write_array(&mut buf, &[2, 3], &[1i32, 2, 3, 4, 5, 6]).unwrap();
        let mut r = &buf[..];
        let (dtype, shape, size) = read_header(&mut r).unwrap();
        assert_eq!((dtype, shape, size), (Dtype::I32, vec![2, 3], 24));
        assert_eq!(r.len(), 24, "the reader is left at the first data byte");
        assert_eq!(&r[..4], &1i32.to_le_bytes());
        assert!(matches!(read_header(&mut &buf[..7]), Err(NpyError::Magic)));
        assert!(matches!(
            read_header(&mut &buf[..20]),
            Err(NpyError::Header(_))
        ));
    }
}
