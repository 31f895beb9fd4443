//! MATLAB level-5 `.mat` files: what `scipy.io.savemat` writes and `scipy.io.loadmat`
//! reads (and MATLAB up to `-v7`). GraspNet-1Billion keeps its per-frame meta data in
//! such files (`poses` of numpy shape `(3, 4, n)`, `intrinsic_matrix` `(3, 3)`,
//! `factor_depth` `[[1000.]]`, `cls_indexes` `(1, n)`).
//!
//! The reader returns every real numeric matrix as float64, in MATLAB's column-major
//! order; it reads compressed (`-v7`, `do_compression=True`) and uncompressed elements in
//! either byte order. The writer writes uncompressed little-endian double matrices.
//! MATLAB `-v7.3` files are HDF5 and are not read.

use std::collections::{BTreeMap, BTreeSet};
use std::io::Read;
use std::path::Path;

use crate::error::{Error, Result};
use crate::io::npz::{c_to_fortran, fortran_to_c};

/// A numeric matrix from a .mat file: MATLAB dims and data in column-major (Fortran)
/// order, as stored.
#[derive(Clone, Debug, PartialEq)]
pub struct MatArray {
    /// Variable name.
    pub name: String,
    /// MATLAB dimensions (at least two), e.g. `[3, 4, 2]` for numpy shape `(3, 4, 2)`.
    pub dims: Vec<usize>,
    /// Elements in column-major order: the first index runs fastest.
    pub data: Vec<f64>,
}

fn element_count(dims: &[usize]) -> Option<usize> {
    dims.iter().try_fold(1usize, |n, &d| n.checked_mul(d))
}

impl MatArray {
    /// A matrix from MATLAB `dims` (at least two) and column-major data; fails unless
    /// `product(dims) == column_major.len()`.
    pub fn new(name: &str, dims: Vec<usize>, column_major: Vec<f64>) -> Result<Self> {
        if dims.len() < 2 {
            return Err(Error::invalid_argument(
                "dims",
                format!(
                    "MATLAB arrays have at least two dimensions, got {dims:?}; use [1, n] for a row vector"
                ),
            ));
        }
        match element_count(&dims) {
            Some(n) if n == column_major.len() => Ok(MatArray {
                name: name.to_owned(),
                dims,
                data: column_major,
            }),
            _ => Err(Error::invalid_argument(
                "column_major",
                format!(
                    "dims {dims:?} need {} values but {} were given",
                    element_count(&dims).map_or_else(|| "too many".to_owned(), |n| n.to_string()),
                    column_major.len()
                ),
            )),
        }
    }

    /// Builds from C-order (row-major) data with numpy shape `shape`, as `savemat`
    /// transposes numpy arrays: the dims are the numpy shape (a 0-d array becomes
    /// `[1, 1]`, a 1-d array of length n the row `[1, n]`, as `savemat`'s default
    /// `oned_as="row"`) and the data is reordered to column-major.
    pub fn from_c_order(name: &str, shape: Vec<usize>, c_order: &[f64]) -> Result<Self> {
        let dims = match shape.as_slice() {
            [] => vec![1, 1],
            [n] => vec![1, *n],
            _ => shape,
        };
        if element_count(&dims) != Some(c_order.len()) {
            return Err(Error::invalid_argument(
                "c_order",
                format!(
                    "shape {dims:?} needs {} values but {} were given",
                    element_count(&dims).map_or_else(|| "too many".to_owned(), |n| n.to_string()),
                    c_order.len()
                ),
            ));
        }
        let data = c_to_fortran(c_order, &dims);
        Self::new(name, dims, data)
    }

    /// Element at a multi-index (as numpy `arr[i, j, k]` after `loadmat`).
    ///
    /// `None` when the index has fewer entries than `dims` or is out of range. Extra
    /// trailing indices must be 0: MATLAB drops trailing singleton dimensions, so a
    /// `(3, 4, 1)` `poses` saved by MATLAB has dims `[3, 4]` and `get(&[i, j, 0])` still
    /// works.
    pub fn get(&self, index: &[usize]) -> Option<f64> {
        if index.len() < self.dims.len() || index[self.dims.len()..].iter().any(|&i| i != 0) {
            return None;
        }
        let mut offset = 0usize;
        let mut stride = 1usize;
        for (&i, &d) in index.iter().zip(&self.dims) {
            if i >= d {
                return None;
            }
            offset = offset.checked_add(i.checked_mul(stride)?)?;
            stride = stride.checked_mul(d)?;
        }
        self.data.get(offset).copied()
    }

    /// Data in C order (row-major for `dims`, as numpy holds the array after `loadmat`).
    pub fn to_c_order(&self) -> Vec<f64> {
        fortran_to_c(&self.data, &self.dims)
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// Whether the matrix has no elements.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }
}

// ---------------------------------------------------------------------------------------
// Constants of the level-5 format
// ---------------------------------------------------------------------------------------

const HEADER_LEN: usize = 128;
const HEADER_TEXT: &str = "MATLAB 5.0 MAT-file, written by tog-core";

const MI_INT8: u32 = 1;
const MI_UINT8: u32 = 2;
const MI_INT16: u32 = 3;
const MI_UINT16: u32 = 4;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_SINGLE: u32 = 7;
const MI_DOUBLE: u32 = 9;
const MI_INT64: u32 = 12;
const MI_UINT64: u32 = 13;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;
const MI_UTF8: u32 = 16;

const MX_DOUBLE: u32 = 6;

const FLAG_COMPLEX: u32 = 0x0800;
const FLAG_LOGICAL: u32 = 0x0200;

fn class_name(class: u32) -> &'static str {
    match class {
        1 => "cell",
        2 => "struct",
        3 => "object",
        4 => "char",
        5 => "sparse",
        6 => "double",
        7 => "single",
        8 => "int8",
        9 => "uint8",
        10 => "int16",
        11 => "uint16",
        12 => "int32",
        13 => "uint32",
        14 => "int64",
        15 => "uint64",
        16 => "function handle",
        17 => "opaque (MATLAB object)",
        _ => "unknown",
    }
}

fn type_name(ty: u32) -> &'static str {
    match ty {
        MI_INT8 => "miINT8",
        MI_UINT8 => "miUINT8",
        MI_INT16 => "miINT16",
        MI_UINT16 => "miUINT16",
        MI_INT32 => "miINT32",
        MI_UINT32 => "miUINT32",
        MI_SINGLE => "miSINGLE",
        MI_DOUBLE => "miDOUBLE",
        MI_INT64 => "miINT64",
        MI_UINT64 => "miUINT64",
        MI_MATRIX => "miMATRIX",
        MI_COMPRESSED => "miCOMPRESSED",
        MI_UTF8 => "miUTF8",
        17 => "miUTF16",
        18 => "miUTF32",
        _ => "unknown type",
    }
}

// ---------------------------------------------------------------------------------------
// Reading
// ---------------------------------------------------------------------------------------

/// Byte order of a file.
#[derive(Clone, Copy, Debug)]
struct Endian {
    big: bool,
}

impl Endian {
    fn bytes<const N: usize>(b: &[u8], at: usize) -> Option<[u8; N]> {
        b.get(at..at.checked_add(N)?)?.try_into().ok()
    }

    fn u16(self, b: &[u8], at: usize) -> Option<u16> {
        let a = Self::bytes(b, at)?;
        Some(if self.big {
            u16::from_be_bytes(a)
        } else {
            u16::from_le_bytes(a)
        })
    }

    fn u32(self, b: &[u8], at: usize) -> Option<u32> {
        let a = Self::bytes(b, at)?;
        Some(if self.big {
            u32::from_be_bytes(a)
        } else {
            u32::from_le_bytes(a)
        })
    }
}

/// One data element inside a region of bytes.
struct Element<'a> {
    ty: u32,
    data: &'a [u8],
    /// Where the next element starts.
    next: usize,
}

/// Reads the data element at `pos` of `region` (normal or small format). Within a
/// matrix, data is padded to 8 bytes; the padding of the last element may be missing.
fn read_element(region: &[u8], pos: usize, e: Endian) -> std::result::Result<Element<'_>, String> {
    let first = e
        .u32(region, pos)
        .ok_or_else(|| format!("data element tag at byte {pos} is truncated"))?;
    if first >> 16 != 0 {
        // Small data element: 2 bytes of size, 2 of type, up to 4 bytes of data.
        let (ty, n) = (first & 0xFFFF, (first >> 16) as usize);
        if n > 4 {
            return Err(format!(
                "small data element at byte {pos} claims {n} bytes; at most 4 fit"
            ));
        }
        let data = region
            .get(pos + 4..pos + 4 + n)
            .ok_or_else(|| format!("small data element at byte {pos} is truncated"))?;
        return Ok(Element {
            ty,
            data,
            next: (pos + 8).min(region.len()),
        });
    }
    let n = e
        .u32(region, pos + 4)
        .ok_or_else(|| format!("data element tag at byte {pos} is truncated"))?
        as usize;
    let start = pos + 8;
    let data = start
        .checked_add(n)
        .and_then(|end| region.get(start..end))
        .ok_or_else(|| {
            format!(
                "data element at byte {pos} ({}) claims {n} bytes but only {} remain; the file is truncated or corrupt",
                type_name(first),
                region.len().saturating_sub(start)
            )
        })?;
    let padded = n.div_ceil(8) * 8;
    Ok(Element {
        ty: first,
        data,
        next: start.saturating_add(padded).min(region.len()),
    })
}

fn decode<const N: usize, T>(
    data: &[u8],
    e: Endian,
    le: fn([u8; N]) -> T,
    be: fn([u8; N]) -> T,
    to_f64: fn(T) -> f64,
) -> Vec<f64> {
    data.chunks_exact(N)
        .map(|chunk| {
            let mut a = [0u8; N];
            a.copy_from_slice(chunk);
            to_f64(if e.big { be(a) } else { le(a) })
        })
        .collect()
}

/// Converts the stored numeric data of any type to float64.
fn decode_numeric(ty: u32, data: &[u8], e: Endian) -> std::result::Result<Vec<f64>, String> {
    let size = match ty {
        MI_INT8 | MI_UINT8 => 1,
        MI_INT16 | MI_UINT16 => 2,
        MI_INT32 | MI_UINT32 | MI_SINGLE => 4,
        MI_DOUBLE | MI_INT64 | MI_UINT64 => 8,
        other => {
            return Err(format!(
                "numeric data is stored as {} ({other}), which is not a numeric type",
                type_name(other)
            ));
        }
    };
    if !data.len().is_multiple_of(size) {
        return Err(format!(
            "{} data of {} bytes is not a whole number of {size}-byte values",
            type_name(ty),
            data.len()
        ));
    }
    Ok(match ty {
        MI_INT8 => data
            .iter()
            .map(|&b| f64::from(i8::from_le_bytes([b])))
            .collect(),
        MI_UINT8 => data.iter().map(|&b| f64::from(b)).collect(),
        MI_INT16 => decode(data, e, i16::from_le_bytes, i16::from_be_bytes, f64::from),
        MI_UINT16 => decode(data, e, u16::from_le_bytes, u16::from_be_bytes, f64::from),
        MI_INT32 => decode(data, e, i32::from_le_bytes, i32::from_be_bytes, f64::from),
        MI_UINT32 => decode(data, e, u32::from_le_bytes, u32::from_be_bytes, f64::from),
        MI_SINGLE => decode(data, e, f32::from_le_bytes, f32::from_be_bytes, f64::from),
        MI_DOUBLE => decode(data, e, f64::from_le_bytes, f64::from_be_bytes, |v| v),
        MI_INT64 => decode(data, e, i64::from_le_bytes, i64::from_be_bytes, |v| {
            v as f64
        }),
        _ => decode(data, e, u64::from_le_bytes, u64::from_be_bytes, |v| {
            v as f64
        }),
    })
}

/// Parses the contents of one miMATRIX element; `None` for skipped classes.
fn parse_matrix(m: &[u8], e: Endian) -> std::result::Result<Option<MatArray>, String> {
    if m.is_empty() {
        return Ok(None); // MATLAB writes empty elements for some empty values
    }
    let flags = read_element(m, 0, e).map_err(|err| format!("array flags: {err}"))?;
    if flags.ty != MI_UINT32 || flags.data.len() < 8 {
        return Err(format!(
            "a matrix must start with 8 bytes of array flags (miUINT32), found {} bytes of {}",
            flags.data.len(),
            type_name(flags.ty)
        ));
    }
    let word = e.u32(flags.data, 0).unwrap_or(0);
    let class = word & 0xFF;
    if matches!(class, 16 | 17) {
        tracing::debug!(class = class_name(class), "skipping a .mat variable");
        return Ok(None);
    }
    if !(1..=15).contains(&class) {
        return Err(format!("unknown array class {class}"));
    }
    let dims_el = read_element(m, flags.next, e).map_err(|err| format!("dimensions: {err}"))?;
    if dims_el.ty != MI_INT32 || !dims_el.data.len().is_multiple_of(4) || dims_el.data.is_empty() {
        return Err(format!(
            "dimensions must be miINT32 values, found {} bytes of {}",
            dims_el.data.len(),
            type_name(dims_el.ty)
        ));
    }
    let dims = dims_el
        .data
        .chunks_exact(4)
        .map(|c| {
            let v = e.u32(c, 0).unwrap_or(0) as i32;
            usize::try_from(v).map_err(|_| format!("negative dimension {v}"))
        })
        .collect::<std::result::Result<Vec<usize>, String>>()?;
    let name_el = read_element(m, dims_el.next, e).map_err(|err| format!("array name: {err}"))?;
    if !matches!(name_el.ty, MI_INT8 | MI_UINT8 | MI_UTF8) {
        return Err(format!(
            "the array name must be miINT8 text, found {}",
            type_name(name_el.ty)
        ));
    }
    let name = String::from_utf8_lossy(name_el.data).into_owned();
    if !(6..=15).contains(&class) {
        if class != 4 {
            tracing::debug!(
                variable = %name,
                class = class_name(class),
                "skipping a non-numeric .mat variable"
            );
        }
        return Ok(None);
    }
    let what = |err: String| format!("variable `{name}`: {err}");
    if word & FLAG_COMPLEX != 0 {
        return Err(what(format!(
            "it is a complex {} matrix; only real matrices are supported",
            class_name(class)
        )));
    }
    let count = element_count(&dims)
        .ok_or_else(|| what(format!("dimensions {dims:?} are impossibly large")))?;
    let real = read_element(m, name_el.next, e).map_err(|err| what(format!("real part: {err}")))?;
    let mut data = decode_numeric(real.ty, real.data, e).map_err(what)?;
    if data.len() != count {
        return Err(what(format!(
            "dimensions {dims:?} need {count} values but the real part holds {}",
            data.len()
        )));
    }
    if word & FLAG_LOGICAL != 0 {
        for v in &mut data {
            *v = if *v != 0.0 { 1.0 } else { 0.0 };
        }
    }
    Ok(Some(MatArray { name, dims, data }))
}

/// Inflates an miCOMPRESSED element into the one data element it holds.
fn inflate(compressed: &[u8], e: Endian, at: usize) -> std::result::Result<Vec<u8>, String> {
    let mut decoder = flate2::read::ZlibDecoder::new(compressed);
    let mut tag = [0u8; 8];
    decoder.read_exact(&mut tag).map_err(|err| {
        format!("compressed element at byte {at}: corrupt or truncated zlib stream: {err}")
    })?;
    let n = e.u32(&tag, 4).unwrap_or(0) as usize;
    let mut out = Vec::with_capacity(8 + n.min(compressed.len().saturating_mul(8)));
    out.extend_from_slice(&tag);
    // Read one byte more than the tag claims: reaching the end of the stream makes the
    // decoder verify its Adler-32 checksum, and extra data is caught.
    decoder
        .take(n as u64 + 1)
        .read_to_end(&mut out)
        .map_err(|err| format!("compressed element at byte {at}: corrupt zlib stream: {err}"))?;
    if out.len() != 8 + n {
        return Err(format!(
            "compressed element at byte {at} holds {}{} bytes but its inner tag claims {n}; the file is truncated or corrupt",
            if out.len() > 8 + n { "more than " } else { "" },
            (out.len() - 8).min(n)
        ));
    }
    Ok(out)
}

fn parse_file(b: &[u8]) -> std::result::Result<BTreeMap<String, MatArray>, String> {
    if b.len() < HEADER_LEN {
        return Err(format!(
            "not a MATLAB level-5 MAT-file: {} bytes is shorter than the 128-byte header",
            b.len()
        ));
    }
    if b[..4].contains(&0) {
        return Err(
            "this looks like a MATLAB level-4 MAT-file; only level 5 (MATLAB 5 to 7, scipy's default) is supported"
                .to_owned(),
        );
    }
    let e = match &b[126..128] {
        b"IM" => Endian { big: false },
        b"MI" => Endian { big: true },
        other => {
            return Err(format!(
                "not a MATLAB level-5 MAT-file: the endian indicator is {other:?}, not \"IM\" or \"MI\""
            ));
        }
    };
    match e.u16(b, 124).unwrap_or(0) {
        0x0100 => {}
        0x0200 => {
            return Err(
                "this is a MATLAB v7.3 MAT-file, which is HDF5; save it with -v7 (or scipy's savemat) instead"
                    .to_owned(),
            );
        }
        v => return Err(format!("unknown MAT-file version {v:#06x}")),
    }
    let mut vars = BTreeMap::new();
    let mut pos = HEADER_LEN;
    while pos < b.len() {
        let ty = e
            .u32(b, pos)
            .ok_or_else(|| format!("data element tag at byte {pos} is truncated"))?;
        let n = e
            .u32(b, pos + 4)
            .ok_or_else(|| format!("data element tag at byte {pos} is truncated"))?
            as usize;
        let start = pos + 8;
        let end = start
            .checked_add(n)
            .filter(|&end| end <= b.len())
            .ok_or_else(|| {
                format!(
                    "variable element at byte {pos} claims {n} bytes but only {} remain; the file is truncated",
                    b.len() - start
                )
            })?;
        let body = &b[start..end];
        let parsed = match ty {
            MI_MATRIX => parse_matrix(body, e),
            MI_COMPRESSED => {
                let inner = inflate(body, e, pos)?;
                let inner_ty = e.u32(&inner, 0).unwrap_or(0);
                if inner_ty != MI_MATRIX {
                    return Err(format!(
                        "compressed element at byte {pos} holds {} ({inner_ty}), expected miMATRIX",
                        type_name(inner_ty)
                    ));
                }
                parse_matrix(&inner[8..], e)
            }
            other => {
                return Err(format!(
                    "element at byte {pos} is {} ({other}); variables are miMATRIX or miCOMPRESSED",
                    type_name(other & 0xFFFF)
                ));
            }
        }
        .map_err(|err| format!("variable element at byte {pos}: {err}"))?;
        if let Some(array) = parsed.filter(|a| !a.name.is_empty()) {
            vars.insert(array.name.clone(), array);
        }
        pos = end;
    }
    Ok(vars)
}

/// All numeric matrices of a file, by variable name. Reads uncompressed and compressed
/// (miCOMPRESSED, zlib) elements;
/// numeric classes double, single, int8..int64, uint8..uint64 and logical (converted to
/// f64); real only (complex → format error);
/// other classes (cell, struct, char, sparse, object) are skipped (char arrays silently,
/// others with a `tracing` debug message).
///
/// Values are converted from the type they are stored as, which may be narrower than
/// their class (MATLAB stores a double matrix of small integers as miUINT8); int64 and
/// uint64 values beyond 2^53 are rounded. Both byte orders are read.
///
/// Errors: [`Error::Io`] when the file cannot be read, [`Error::Format`] (naming the file,
/// the byte offset and what was wrong) for anything else.
pub fn read_mat(path: &Path) -> Result<BTreeMap<String, MatArray>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_file(&bytes).map_err(|reason| Error::format(path, reason))
}

// ---------------------------------------------------------------------------------------
// Writing
// ---------------------------------------------------------------------------------------

fn put_u32(out: &mut Vec<u8>, v: u32, e: Endian) {
    out.extend_from_slice(&if e.big {
        v.to_be_bytes()
    } else {
        v.to_le_bytes()
    });
}

/// Appends a data element (normal format), padded to 8 bytes.
fn put_element(
    out: &mut Vec<u8>,
    ty: u32,
    data: &[u8],
    e: Endian,
) -> std::result::Result<(), String> {
    let n = u32::try_from(data.len()).map_err(|_| {
        format!(
            "a data element of {} bytes is too large for a MAT-file",
            data.len()
        )
    })?;
    put_u32(out, ty, e);
    put_u32(out, n, e);
    out.extend_from_slice(data);
    out.extend(std::iter::repeat_n(
        0u8,
        data.len().div_ceil(8) * 8 - data.len(),
    ));
    Ok(())
}

fn check_name(name: &str) -> std::result::Result<(), String> {
    let mut chars = name.chars();
    let valid = chars.next().is_some_and(|c| c.is_ascii_alphabetic())
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
        && name.len() <= 63;
    if valid {
        Ok(())
    } else {
        Err(format!(
            "`{name}` is not a MATLAB variable name (a letter, then letters, digits or `_`, at most 63 in all)"
        ))
    }
}

/// Bytes of a level-5 file of double matrices in the given byte order.
fn encode(arrays: &[MatArray], e: Endian) -> std::result::Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(
        HEADER_LEN
            + arrays
                .iter()
                .map(|a| 64 + a.name.len() + 8 * a.data.len())
                .sum::<usize>(),
    );
    let mut text = HEADER_TEXT.as_bytes().to_vec();
    text.resize(116, b' ');
    out.extend_from_slice(&text);
    out.extend_from_slice(&[0; 8]); // subsystem data offset: none
    out.extend_from_slice(&if e.big {
        0x0100u16.to_be_bytes()
    } else {
        0x0100u16.to_le_bytes()
    });
    out.extend_from_slice(if e.big { b"MI" } else { b"IM" });
    let mut seen = BTreeSet::new();
    for a in arrays {
        check_name(&a.name)?;
        if !seen.insert(a.name.as_str()) {
            return Err(format!("variable `{}` is given twice", a.name));
        }
        if a.dims.len() < 2 {
            return Err(format!(
                "variable `{}` has dims {:?}; MATLAB arrays have at least two",
                a.name, a.dims
            ));
        }
        if element_count(&a.dims) != Some(a.data.len()) {
            return Err(format!(
                "variable `{}` has dims {:?} but {} values",
                a.name,
                a.dims,
                a.data.len()
            ));
        }
        let mut m = Vec::with_capacity(64 + a.name.len() + 8 * a.data.len());
        let mut flags = Vec::with_capacity(8);
        put_u32(&mut flags, MX_DOUBLE, e);
        put_u32(&mut flags, 0, e);
        put_element(&mut m, MI_UINT32, &flags, e)?;
        let mut dims = Vec::with_capacity(4 * a.dims.len());
        for &d in &a.dims {
            let d = i32::try_from(d)
                .map_err(|_| format!("variable `{}`: dimension {d} is too large", a.name))?;
            put_u32(&mut dims, d as u32, e);
        }
        put_element(&mut m, MI_INT32, &dims, e)?;
        put_element(&mut m, MI_INT8, a.name.as_bytes(), e)?;
        let mut real = Vec::with_capacity(8 * a.data.len());
        for &v in &a.data {
            real.extend_from_slice(&if e.big {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            });
        }
        put_element(&mut m, MI_DOUBLE, &real, e)
            .map_err(|err| format!("variable `{}`: {err}", a.name))?;
        put_element(&mut out, MI_MATRIX, &m, e)
            .map_err(|err| format!("variable `{}`: {err}", a.name))?;
    }
    Ok(out)
}

/// Writes a little-endian level-5 file of double matrices, uncompressed, like
/// `savemat(path, dict, do_compression=False)`: 128-byte header
/// (116 bytes descriptive text padded with spaces — the fixed text
/// "MATLAB 5.0 MAT-file, written by tog-core", so output is deterministic —
/// 8 bytes subsystem offset of zeros, version 0x0100, endian indicator "IM"), then one
/// miMATRIX element per array in the order given.
///
/// Errors: [`Error::InvalidArgument`] for names that are not MATLAB identifiers,
/// duplicate names, dims that do not match the data or a variable of 4 GiB or more;
/// [`Error::Io`] when the file cannot be written.
pub fn write_mat(path: &Path, arrays: &[MatArray]) -> Result<()> {
    let bytes = encode(arrays, Endian { big: false }).map_err(|reason| {
        Error::invalid_argument(
            "arrays",
            format!("cannot write {}: {reason}", path.display()),
        )
    })?;
    std::fs::write(path, bytes).map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::test_util::assert_format_error;
    use std::io::Write;

    fn fixture(name: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures")
            .join(name)
    }

    const LE: Endian = Endian { big: false };
    const BE: Endian = Endian { big: true };

    fn poses() -> MatArray {
        let c: Vec<f64> = (0..24).map(|i| f64::from(i) * 0.25 - 1.0).collect();
        MatArray::from_c_order("poses", vec![3, 4, 2], &c).expect("poses")
    }

    fn sample() -> Vec<MatArray> {
        vec![
            poses(),
            MatArray::from_c_order(
                "intrinsic_matrix",
                vec![3, 3],
                &[631.5, 0.0, 638.4, 0.0, 631.2, 366.3, 0.0, 0.0, 1.0],
            )
            .expect("k"),
            MatArray::new("factor_depth", vec![1, 1], vec![1000.0]).expect("f"),
            MatArray::new("cls_indexes", vec![1, 3], vec![1.0, 5.0, 12.0]).expect("c"),
            MatArray::new("empty", vec![0, 0], vec![]).expect("e"),
            MatArray::new("x", vec![1, 2], vec![f64::NAN, -0.0]).expect("x"),
        ]
    }

    fn assert_same(a: &MatArray, b: &MatArray) {
        assert_eq!(a.name, b.name);
        assert_eq!(a.dims, b.dims, "{}", a.name);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&a.data), bits(&b.data), "{}", a.name);
    }

    #[test]
    fn round_trip_and_deterministic_output() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("meta.mat");
        let arrays = sample();
        write_mat(&path, &arrays).expect("write");
        let back = read_mat(&path).expect("read");
        assert_eq!(back.len(), arrays.len());
        for a in &arrays {
            assert_same(a, &back[&a.name]);
        }
        let first = std::fs::read(&path).expect("bytes");
        assert!(first.starts_with(HEADER_TEXT.as_bytes()));
        assert_eq!(&first[116..128], b"\0\0\0\0\0\0\0\0\x00\x01IM");
        write_mat(&path, &arrays).expect("write again");
        assert_eq!(std::fs::read(&path).expect("bytes"), first);
    }

    #[test]
    fn big_endian_files_read_the_same() {
        let arrays = sample();
        let bytes = encode(&arrays, BE).expect("encode");
        assert_eq!(&bytes[124..128], b"\x01\x00MI");
        let back = parse_file(&bytes).expect("parse");
        for a in &arrays {
            assert_same(a, &back[&a.name]);
        }
    }

    #[test]
    fn c_order_conversions_and_get_agree() {
        // numpy: arr = np.arange(24.).reshape(3, 4, 2) * 0.25 - 1; arr[i, j, k] == c[i*8 + j*2 + k]
        let c: Vec<f64> = (0..24).map(|i| f64::from(i) * 0.25 - 1.0).collect();
        let p = poses();
        assert_eq!(p.dims, [3, 4, 2]);
        assert_eq!(p.to_c_order(), c);
        for i in 0..3 {
            for j in 0..4 {
                for k in 0..2 {
                    let v = c[i * 8 + j * 2 + k];
                    assert_eq!(p.get(&[i, j, k]), Some(v));
                    // column-major storage: the first index runs fastest
                    assert_eq!(p.data[i + 3 * j + 12 * k], v);
                }
            }
        }
        assert_eq!(p.get(&[3, 0, 0]), None);
        assert_eq!(p.get(&[0, 4, 0]), None);
        assert_eq!(p.get(&[0, 0, 2]), None);
        assert_eq!(p.get(&[0, 0]), None);
        assert_eq!(p.get(&[0, 0, 1, 0]), Some(c[1]));
        assert_eq!(p.get(&[0, 0, 1, 1]), None);
        // MATLAB drops trailing singleton dims: a (3, 4, 1) pose array has dims [3, 4].
        let one = MatArray::from_c_order("poses", vec![3, 4], &c[..12]).expect("one");
        assert_eq!(one.get(&[2, 3, 0]), Some(c[11]));
        assert_eq!(
            MatArray::new("poses", one.dims.clone(), one.data.clone()).expect("m"),
            one
        );
        // 0-d and 1-d numpy arrays, as savemat writes them.
        let s = MatArray::from_c_order("s", vec![], &[2.0]).expect("s");
        assert_eq!(
            (s.dims.as_slice(), s.get(&[0, 0])),
            ([1, 1].as_slice(), Some(2.0))
        );
        let r = MatArray::from_c_order("r", vec![3], &[1.0, 2.0, 3.0]).expect("r");
        assert_eq!(r.dims, [1, 3]);
        assert_eq!(r.get(&[0, 2]), Some(3.0));
        assert_eq!(r.len(), 3);
        assert!(!r.is_empty());
        // Bad shapes.
        assert!(matches!(
            MatArray::from_c_order("p", vec![3, 4], &c),
            Err(Error::InvalidArgument { .. })
        ));
        assert!(MatArray::new("p", vec![24], c.clone()).is_err());
        assert!(MatArray::new("p", vec![5, 5], c.clone()).is_err());
        assert!(MatArray::new("p", vec![usize::MAX, 3], c).is_err());
    }

    /// The fixtures, generated with scipy 1.17.1 / numpy 2.4.6 by
    ///
    /// ```text
    /// python3 -m venv /tmp/scipyvenv && /tmp/scipyvenv/bin/pip install numpy scipy
    /// cd tog-core/tests/fixtures && /tmp/scipyvenv/bin/python - <<'EOF'
    /// import numpy as np
    /// from scipy.io import savemat
    /// d = dict(
    ///     poses=np.arange(24, dtype=np.float64).reshape(3, 4, 2) * 0.25 - 1.0,
    ///     intrinsic_matrix=np.array([[631.5, 0.0, 638.4], [0.0, 631.2, 366.3], [0.0, 0.0, 1.0]]),
    ///     factor_depth=np.array([[1000.0]]),
    ///     cls_indexes=np.array([[1, 5, 12]]),
    ///     f32=np.array([[1.5, -2.25], [3.0, 0.1]], dtype=np.float32),
    ///     u8=np.array([[0, 7, 255]], dtype=np.uint8),
    ///     mask=np.array([[True, False], [False, True]]),
    ///     label="graspnet",
    /// )
    /// savemat("scipy_savemat.mat", d, do_compression=False)
    /// savemat("scipy_savemat_compressed.mat", d, do_compression=True)
    /// EOF
    /// ```
    #[test]
    fn reads_scipy_savemat_files() {
        for file in ["scipy_savemat.mat", "scipy_savemat_compressed.mat"] {
            let m = read_mat(&fixture(file)).expect(file);
            let keys: Vec<&str> = m.keys().map(String::as_str).collect();
            assert_eq!(
                keys,
                [
                    "cls_indexes",
                    "f32",
                    "factor_depth",
                    "intrinsic_matrix",
                    "mask",
                    "poses",
                    "u8"
                ],
                "{file}: the char variable `label` is skipped"
            );
            assert_same(&m["poses"], &poses());
            let k = &m["intrinsic_matrix"];
            assert_eq!(k.dims, [3, 3]);
            assert_eq!(
                k.to_c_order(),
                [631.5, 0.0, 638.4, 0.0, 631.2, 366.3, 0.0, 0.0, 1.0]
            );
            assert_eq!(k.get(&[0, 2]), Some(638.4));
            assert_eq!(k.get(&[1, 2]), Some(366.3));
            assert_eq!(m["factor_depth"].dims, [1, 1]);
            assert_eq!(m["factor_depth"].data, [1000.0]);
            assert_eq!(m["cls_indexes"].dims, [1, 3]);
            assert_eq!(m["cls_indexes"].data, [1.0, 5.0, 12.0]);
            let f = &m["f32"];
            assert_eq!(f.dims, [2, 2]);
            assert_eq!(f.to_c_order(), [1.5, -2.25, 3.0, f64::from(0.1f32)]);
            assert_eq!(m["u8"].data, [0.0, 7.0, 255.0]);
            assert_eq!(m["mask"].dims, [2, 2]);
            assert_eq!(m["mask"].data, [1.0, 0.0, 0.0, 1.0]);
        }
    }

    /// Writes the file `scipy.io.loadmat` (scipy 1.17.1) was checked against, by hand, once:
    ///
    /// ```text
    /// TOG_IO_CHECK_DIR=/tmp/togcheck cargo test -p tog-core --lib io:: -- --ignored
    /// /tmp/scipyvenv/bin/python - <<'EOF'
    /// import numpy as np
    /// from scipy.io import loadmat, whosmat
    /// m = loadmat("/tmp/togcheck/tog_meta.mat")
    /// print(m["__header__"], m["__version__"])
    /// print(whosmat("/tmp/togcheck/tog_meta.mat"))
    /// poses = np.arange(24, dtype=np.float64).reshape(3, 4, 2) * 0.25 - 1.0
    /// assert m["poses"].dtype == np.float64 and m["poses"].shape == (3, 4, 2) and np.array_equal(m["poses"], poses)
    /// assert np.array_equal(m["intrinsic_matrix"], [[631.5, 0.0, 638.4], [0.0, 631.2, 366.3], [0.0, 0.0, 1.0]])
    /// assert m["factor_depth"].shape == (1, 1) and m["factor_depth"][0, 0] == 1000.0
    /// assert m["cls_indexes"].shape == (1, 3) and np.array_equal(m["cls_indexes"], [[1, 5, 12]])
    /// assert m["empty"].shape == (0, 0)
    /// assert m["x"].shape == (1, 2) and np.isnan(m["x"][0, 0]) and m["x"][0, 1] == 0 and np.signbit(m["x"][0, 1])
    /// print("scipy loadmat OK")
    /// EOF
    /// ```
    ///
    /// which printed
    ///
    /// ```text
    /// b'MATLAB 5.0 MAT-file, written by tog-core' 1.0
    /// [('poses', (3, 4, 2), 'double'), ('intrinsic_matrix', (3, 3), 'double'), ('factor_depth', (1, 1), 'double'), ('cls_indexes', (1, 3), 'double'), ('empty', (0, 0), 'double'), ('x', (1, 2), 'double')]
    /// scipy loadmat OK
    /// ```
    #[test]
    #[ignore = "writes a file for a manual check with scipy"]
    fn write_file_for_the_scipy_check() {
        let dir = std::env::var_os("TOG_IO_CHECK_DIR")
            .map_or_else(std::env::temp_dir, std::path::PathBuf::from);
        std::fs::create_dir_all(&dir).expect("dir");
        write_mat(&dir.join("tog_meta.mat"), &sample()).expect("write");
    }

    /// A file of hand-made elements, with the standard header.
    fn file_of(elements: &[u8], e: Endian) -> Vec<u8> {
        let mut out = encode(&[], e).expect("header");
        out.extend_from_slice(elements);
        out
    }

    /// A miMATRIX element with the given class/flags word, dims, name and real-part
    /// element bytes, optionally compressed.
    fn matrix(
        word: u32,
        dims: &[i32],
        name: &str,
        real: &[u8],
        e: Endian,
        small_name: bool,
    ) -> Vec<u8> {
        let mut m = Vec::new();
        let mut flags = Vec::new();
        put_u32(&mut flags, word, e);
        put_u32(&mut flags, 0, e);
        put_element(&mut m, MI_UINT32, &flags, e).expect("flags");
        let mut d = Vec::new();
        for &v in dims {
            put_u32(&mut d, v as u32, e);
        }
        put_element(&mut m, MI_INT32, &d, e).expect("dims");
        if small_name {
            assert!(name.len() <= 4);
            put_u32(&mut m, ((name.len() as u32) << 16) | MI_INT8, e);
            let mut n = name.as_bytes().to_vec();
            n.resize(4, 0);
            m.extend_from_slice(&n);
        } else {
            put_element(&mut m, MI_INT8, name.as_bytes(), e).expect("name");
        }
        m.extend_from_slice(real);
        let mut out = Vec::new();
        put_element(&mut out, MI_MATRIX, &m, e).expect("matrix");
        out
    }

    fn compress(element: &[u8], e: Endian) -> Vec<u8> {
        let mut z = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::new(6));
        z.write_all(element).expect("zlib");
        let data = z.finish().expect("zlib");
        let mut out = Vec::new();
        put_u32(&mut out, MI_COMPRESSED, e);
        put_u32(&mut out, data.len() as u32, e);
        out.extend_from_slice(&data);
        out
    }

    fn small(ty: u32, data: &[u8], e: Endian) -> Vec<u8> {
        let mut out = Vec::new();
        put_u32(&mut out, ((data.len() as u32) << 16) | ty, e);
        let mut d = data.to_vec();
        d.resize(4, 0);
        out.extend_from_slice(&d);
        out
    }

    fn element(ty: u32, data: &[u8], e: Endian) -> Vec<u8> {
        let mut out = Vec::new();
        put_element(&mut out, ty, data, e).expect("element");
        out
    }

    #[test]
    fn stored_types_narrower_than_the_class_small_elements_and_compression() {
        for e in [LE, BE] {
            // values as bytes in the file's byte order
            fn bytes<T: Copy, const N: usize>(
                v: &[T],
                big: bool,
                le: fn(T) -> [u8; N],
                be: fn(T) -> [u8; N],
            ) -> Vec<u8> {
                v.iter()
                    .flat_map(|&x| if big { be(x) } else { le(x) })
                    .collect()
            }
            let w16 = |v: &[i16]| bytes(v, e.big, i16::to_le_bytes, i16::to_be_bytes);
            let w32f = |v: &[f32]| bytes(v, e.big, f32::to_le_bytes, f32::to_be_bytes);
            let w64 = |v: &[u64]| bytes(v, e.big, u64::to_le_bytes, u64::to_be_bytes);
            let mut elements = Vec::new();
            // A double matrix of small integers stored as miUINT8, in a small element.
            elements.extend(matrix(
                6,
                &[1, 3],
                "a",
                &small(MI_UINT8, &[1, 5, 12], e),
                e,
                true,
            ));
            // int16 data of a double, a negative int8, a single, a uint64 class.
            elements.extend(matrix(
                6,
                &[2, 1],
                "b16",
                &element(MI_INT16, &w16(&[-300, 7]), e),
                e,
                false,
            ));
            elements.extend(matrix(
                8,
                &[1, 1],
                "i8",
                &small(MI_INT8, &[0xFF], e),
                e,
                true,
            ));
            elements.extend(matrix(
                7,
                &[1, 2],
                "sgl",
                &element(MI_SINGLE, &w32f(&[0.5, -4.0]), e),
                e,
                true,
            ));
            elements.extend(compress(
                &matrix(
                    15,
                    &[1, 1],
                    "big",
                    &element(MI_UINT64, &w64(&[1 << 60]), e),
                    e,
                    true,
                ),
                e,
            ));
            // logical stored as uint8 with values other than 1
            elements.extend(matrix(
                9 | FLAG_LOGICAL,
                &[1, 3],
                "lgc",
                &small(MI_UINT8, &[0, 2, 1], e),
                e,
                true,
            ));
            // Skipped: a cell, a struct, a char and an empty element.
            elements.extend(matrix(1, &[0, 0], "cell", &[], e, true));
            elements.extend(matrix(2, &[1, 1], "st", &[], e, true));
            elements.extend(matrix(
                4,
                &[1, 2],
                "txt",
                &small(MI_UINT16, b"h\0i\0", e),
                e,
                true,
            ));
            elements.extend(element(MI_MATRIX, &[], e));
            let m = parse_file(&file_of(&elements, e)).expect("parse");
            let keys: Vec<&str> = m.keys().map(String::as_str).collect();
            assert_eq!(keys, ["a", "b16", "big", "i8", "lgc", "sgl"]);
            assert_eq!(m["a"].data, [1.0, 5.0, 12.0]);
            assert_eq!(m["b16"].data, [-300.0, 7.0]);
            assert_eq!(m["i8"].data, [-1.0]);
            assert_eq!(m["sgl"].data, [0.5, -4.0]);
            assert_eq!(m["big"].data, [(1u64 << 60) as f64]);
            assert_eq!(m["lgc"].data, [0.0, 1.0, 1.0]);
        }
    }

    #[test]
    fn bad_files_are_format_errors_naming_the_file() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("bad.mat");
        let check = |bytes: &[u8], needle: &str| {
            std::fs::write(&path, bytes).expect("write");
            assert_format_error(read_mat(&path), "bad.mat", needle);
        };
        check(b"", "shorter than the 128-byte header");
        check(&[b'x'; 200], "endian indicator");
        let mut v4 = vec![0u8; 200];
        v4[126..128].copy_from_slice(b"IM");
        check(&v4, "level-4");
        let mut v73 = encode(&[], LE).expect("header");
        v73[124..126].copy_from_slice(&0x0200u16.to_le_bytes());
        check(&v73, "v7.3");
        // complex
        let mut re_im = element(MI_DOUBLE, &1.0f64.to_le_bytes(), LE);
        re_im.extend(element(MI_DOUBLE, &2.0f64.to_le_bytes(), LE));
        check(
            &file_of(
                &matrix(6 | FLAG_COMPLEX, &[1, 1], "z", &re_im, LE, true),
                LE,
            ),
            "complex",
        );
        // absurd sizes: a huge element, huge dims, negative dims
        let mut huge = file_of(&[], LE);
        huge.extend_from_slice(&MI_MATRIX.to_le_bytes());
        huge.extend_from_slice(&0xFFFF_FF00u32.to_le_bytes());
        huge.extend_from_slice(&[0; 16]);
        check(&huge, "claims 4294967040 bytes");
        let one = element(MI_DOUBLE, &1.0f64.to_le_bytes(), LE);
        check(
            &file_of(
                &matrix(6, &[i32::MAX, i32::MAX, i32::MAX], "h", &one, LE, true),
                LE,
            ),
            "impossibly large",
        );
        check(
            &file_of(&matrix(6, &[-1, 1], "n", &one, LE, true), LE),
            "negative dimension",
        );
        check(
            &file_of(&matrix(6, &[2, 2], "short", &one, LE, false), LE),
            "need 4 values",
        );
        check(
            &file_of(
                &matrix(6, &[1, 1], "t", &element(MI_UTF8, b"x", LE), LE, true),
                LE,
            ),
            "not a numeric type",
        );
        check(
            &file_of(&element(MI_DOUBLE, &[0; 8], LE), LE),
            "variables are miMATRIX",
        );
        // corrupt zlib
        let mut z = compress(&matrix(6, &[1, 1], "c", &one, LE, true), LE);
        let last = z.len() - 6;
        z[last] ^= 0xFF;
        z[12] ^= 0xFF;
        check(&file_of(&z, LE), "compressed element at byte 128");
        let mut z = compress(&matrix(6, &[1, 1], "c", &one, LE, true), LE);
        z.truncate(z.len() - 10);
        let n = (z.len() - 8) as u32;
        z[4..8].copy_from_slice(&n.to_le_bytes());
        check(&file_of(&z, LE), "compressed element at byte 128");
        // A corrupt byte in a stored (uncompressed) deflate block only the checksum catches.
        let plain = matrix(6, &[1, 1], "c", &one, LE, true);
        let mut zl = flate2::write::ZlibEncoder::new(Vec::new(), flate2::Compression::none());
        zl.write_all(&plain).expect("zlib");
        let mut zdata = zl.finish().expect("zlib");
        let at = zdata.len() - 4 - 3; // inside the last double, before the Adler-32
        zdata[at] ^= 0x01;
        let mut z = Vec::new();
        put_u32(&mut z, MI_COMPRESSED, LE);
        put_u32(&mut z, zdata.len() as u32, LE);
        z.extend_from_slice(&zdata);
        check(&file_of(&z, LE), "zlib stream");
        check(&file_of(&compress(&one, LE), LE), "expected miMATRIX");
    }

    #[test]
    fn every_truncation_and_flipped_byte_is_handled() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("cut.mat");
        for file in ["scipy_savemat.mat", "scipy_savemat_compressed.mat"] {
            let bytes = std::fs::read(fixture(file)).expect("fixture");
            // Element boundaries, where a prefix is a valid file with fewer variables.
            let mut boundaries = vec![HEADER_LEN];
            let mut pos = HEADER_LEN;
            while pos < bytes.len() {
                pos += 8 + LE.u32(&bytes, pos + 4).expect("tag") as usize;
                boundaries.push(pos);
            }
            for len in 0..bytes.len() {
                let result = parse_file(&bytes[..len]);
                assert_eq!(
                    result.is_ok(),
                    boundaries.contains(&len),
                    "{file} cut at {len}: {result:?}"
                );
            }
            let cut = &bytes[..bytes.len() - 3];
            std::fs::write(&path, cut).expect("write");
            assert_format_error(read_mat(&path), "cut.mat", "truncated");
            for i in 0..bytes.len() {
                for bit in [0x01u8, 0x10, 0x80] {
                    let mut b = bytes.clone();
                    b[i] ^= bit;
                    if let Err(e) = parse_file(&b) {
                        assert!(!e.is_empty());
                    }
                }
            }
        }
    }

    #[test]
    fn writer_rejects_bad_input() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("w.mat");
        let ok = MatArray::new("ok", vec![1, 1], vec![1.0]).expect("ok");
        for (arrays, needle) in [
            (vec![ok.clone(), ok.clone()], "twice"),
            (
                vec![MatArray {
                    name: "1abc".to_owned(),
                    ..ok.clone()
                }],
                "not a MATLAB variable name",
            ),
            (
                vec![MatArray {
                    dims: vec![2, 2],
                    ..ok.clone()
                }],
                "but 1 values",
            ),
            (
                vec![MatArray {
                    dims: vec![1],
                    ..ok.clone()
                }],
                "at least two",
            ),
        ] {
            let err = write_mat(&path, &arrays).expect_err(needle);
            assert!(matches!(err, Error::InvalidArgument { .. }), "{err}");
            let msg = err.to_string();
            assert!(msg.contains(needle) && msg.contains("w.mat"), "{msg}");
        }
        assert!(!path.exists());
        let err = write_mat(&dir.path().join("no/dir/x.mat"), &[ok]).expect_err("io");
        assert!(matches!(err, Error::Io { .. }), "{err}");
    }
}
