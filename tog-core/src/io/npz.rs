//! numpy `.npz` archives: zip files of `.npy` arrays, as `np.savez` and
//! `np.savez_compressed` write them and `np.load` reads them.
//!
//! The reader handles what numpy (any version since 1.x) and other zip writers put in
//! such files: stored and deflated members, data descriptors, ZIP64 extra fields (numpy
//! writes every member with `force_zip64=True`) and ZIP64 end-of-central-directory
//! records. Every member's CRC-32 is checked. The `.npy` members may use header format
//! 1.0, 2.0 or 3.0, either byte order and C or Fortran order; Fortran arrays are returned
//! transposed to C order.
//!
//! The writer produces a plain zip (no ZIP64, fixed timestamps, no extra fields) whose
//! bytes depend only on the arrays, so writing the same arrays twice gives identical
//! files.

use std::borrow::Cow;
use std::collections::{BTreeMap, BTreeSet};
use std::fs::File;
use std::io::{BufWriter, Read, Write};
use std::path::Path;

use crate::error::{Error, Result};

/// Element data of one array, in C order.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum NpyData {
    /// `<f4`: float32.
    F32(Vec<f32>),
    /// `<f8`: float64.
    F64(Vec<f64>),
    /// `|b1`: bool.
    Bool(Vec<bool>),
    /// `|u1`: uint8.
    U8(Vec<u8>),
    /// `<i4`: int32.
    I32(Vec<i32>),
    /// `<i8`: int64.
    I64(Vec<i64>),
    /// `|i1`: int8.
    I8(Vec<i8>),
    /// `<i2`: int16.
    I16(Vec<i16>),
    /// `<u2`: uint16.
    U16(Vec<u16>),
    /// `<u4`: uint32.
    U32(Vec<u32>),
    /// `<u8`: uint64.
    U64(Vec<u64>),
}

/// Runs `$body` with `$v` bound to the vector inside any [`NpyData`] variant.
macro_rules! with_data {
    ($data:expr, $v:ident => $body:expr) => {
        match $data {
            NpyData::F32($v) => $body,
            NpyData::F64($v) => $body,
            NpyData::Bool($v) => $body,
            NpyData::U8($v) => $body,
            NpyData::I32($v) => $body,
            NpyData::I64($v) => $body,
            NpyData::I8($v) => $body,
            NpyData::I16($v) => $body,
            NpyData::U16($v) => $body,
            NpyData::U32($v) => $body,
            NpyData::U64($v) => $body,
        }
    };
}

/// Maps the vector inside any [`NpyData`] variant to a vector of the same type.
macro_rules! map_data {
    ($data:expr, $v:ident => $body:expr) => {
        match $data {
            NpyData::F32($v) => NpyData::F32($body),
            NpyData::F64($v) => NpyData::F64($body),
            NpyData::Bool($v) => NpyData::Bool($body),
            NpyData::U8($v) => NpyData::U8($body),
            NpyData::I32($v) => NpyData::I32($body),
            NpyData::I64($v) => NpyData::I64($body),
            NpyData::I8($v) => NpyData::I8($body),
            NpyData::I16($v) => NpyData::I16($body),
            NpyData::U16($v) => NpyData::U16($body),
            NpyData::U32($v) => NpyData::U32($body),
            NpyData::U64($v) => NpyData::U64($body),
        }
    };
}

impl NpyData {
    /// Number of elements.
    pub fn len(&self) -> usize {
        with_data!(self, v => v.len())
    }

    /// Whether there are no elements.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The numpy dtype string this data is written with (`"<f4"`, `"|b1"`, ...).
    pub fn descr(&self) -> &'static str {
        match self {
            NpyData::F32(_) => "<f4",
            NpyData::F64(_) => "<f8",
            NpyData::Bool(_) => "|b1",
            NpyData::U8(_) => "|u1",
            NpyData::I32(_) => "<i4",
            NpyData::I64(_) => "<i8",
            NpyData::I8(_) => "|i1",
            NpyData::I16(_) => "<i2",
            NpyData::U16(_) => "<u2",
            NpyData::U32(_) => "<u4",
            NpyData::U64(_) => "<u8",
        }
    }

    fn item_size(&self) -> usize {
        match self {
            NpyData::Bool(_) | NpyData::U8(_) | NpyData::I8(_) => 1,
            NpyData::I16(_) | NpyData::U16(_) => 2,
            NpyData::F32(_) | NpyData::I32(_) | NpyData::U32(_) => 4,
            NpyData::F64(_) | NpyData::I64(_) | NpyData::U64(_) => 8,
        }
    }
}

/// Conversions every element type supports.
trait Element: Copy {
    fn to_f64(self) -> f64;
    fn to_f32(self) -> f32;
    fn is_nonzero(self) -> bool;
    fn put_le(self, out: &mut Vec<u8>);
}

macro_rules! numeric_element {
    ($($t:ty),*) => {$(
        impl Element for $t {
            #[allow(clippy::cast_lossless, clippy::unnecessary_cast)]
            fn to_f64(self) -> f64 {
                self as f64
            }
            #[allow(clippy::cast_lossless, clippy::unnecessary_cast)]
            fn to_f32(self) -> f32 {
                self as f32
            }
            #[allow(clippy::float_cmp)]
            fn is_nonzero(self) -> bool {
                self != (0 as $t)
            }
            fn put_le(self, out: &mut Vec<u8>) {
                out.extend_from_slice(&self.to_le_bytes());
            }
        }
    )*};
}
numeric_element!(f32, f64, u8, i8, i16, u16, i32, u32, i64, u64);

impl Element for bool {
    fn to_f64(self) -> f64 {
        f64::from(u8::from(self))
    }
    fn to_f32(self) -> f32 {
        f32::from(u8::from(self))
    }
    fn is_nonzero(self) -> bool {
        self
    }
    fn put_le(self, out: &mut Vec<u8>) {
        out.push(u8::from(self));
    }
}

/// One array: shape and data (C order).
#[derive(Clone, Debug, PartialEq)]
pub struct NpyArray {
    /// numpy shape (`()` for a 0-d scalar, which holds one element).
    pub shape: Vec<usize>,
    /// Elements in C (row-major) order.
    pub data: NpyData,
}

/// Number of elements of `shape`, or `None` on overflow.
fn element_count(shape: &[usize]) -> Option<usize> {
    shape.iter().try_fold(1usize, |n, &d| n.checked_mul(d))
}

/// numpy's `repr` of a shape tuple: `()`, `(5,)`, `(3, 4)`.
fn shape_repr(shape: &[usize]) -> String {
    match shape {
        [] => "()".to_owned(),
        [n] => format!("({n},)"),
        _ => {
            let dims: Vec<String> = shape.iter().map(usize::to_string).collect();
            format!("({})", dims.join(", "))
        }
    }
}

impl NpyArray {
    /// An array of any element type; fails unless the shape holds exactly `data.len()`
    /// elements.
    pub fn new(shape: Vec<usize>, data: NpyData) -> Result<Self> {
        match element_count(&shape) {
            Some(n) if n == data.len() => Ok(NpyArray { shape, data }),
            _ => Err(Error::invalid_argument(
                "data",
                format!(
                    "shape {} needs {} elements but {} were given",
                    shape_repr(&shape),
                    element_count(&shape).map_or_else(|| "too many".to_owned(), |n| n.to_string()),
                    data.len()
                ),
            )),
        }
    }

    /// A float32 array (C order); fails unless `product(shape) == data.len()`.
    pub fn f32(shape: Vec<usize>, data: Vec<f32>) -> Result<Self> {
        Self::new(shape, NpyData::F32(data))
    }

    /// A float64 array (C order); fails unless `product(shape) == data.len()`.
    pub fn f64(shape: Vec<usize>, data: Vec<f64>) -> Result<Self> {
        Self::new(shape, NpyData::F64(data))
    }

    /// A bool array (C order); fails unless `product(shape) == data.len()`.
    pub fn bool(shape: Vec<usize>, data: Vec<bool>) -> Result<Self> {
        Self::new(shape, NpyData::Bool(data))
    }

    /// A uint8 array (C order); fails unless `product(shape) == data.len()`.
    pub fn u8(shape: Vec<usize>, data: Vec<u8>) -> Result<Self> {
        Self::new(shape, NpyData::U8(data))
    }

    /// An int32 array (C order); fails unless `product(shape) == data.len()`.
    pub fn i32(shape: Vec<usize>, data: Vec<i32>) -> Result<Self> {
        Self::new(shape, NpyData::I32(data))
    }

    /// An int64 array (C order); fails unless `product(shape) == data.len()`.
    pub fn i64(shape: Vec<usize>, data: Vec<i64>) -> Result<Self> {
        Self::new(shape, NpyData::I64(data))
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// Whether the array has no elements.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// The numpy dtype string (`"<f4"`, `"|b1"`, ...).
    pub fn descr(&self) -> &'static str {
        self.data.descr()
    }

    /// Elements converted to float32, C order (bool → 0/1; wide integers and float64
    /// are rounded).
    pub fn to_f32(&self) -> Vec<f32> {
        with_data!(&self.data, v => v.iter().map(|x| x.to_f32()).collect())
    }

    /// Elements converted to float64, C order (bool → 0/1; 64-bit integers beyond 2^53
    /// are rounded).
    pub fn to_f64(&self) -> Vec<f64> {
        with_data!(&self.data, v => v.iter().map(|x| x.to_f64()).collect())
    }

    /// Elements as bools, C order: nonzero → `true` (NaN counts as nonzero, as in numpy).
    pub fn to_bool(&self) -> Vec<bool> {
        with_data!(&self.data, v => v.iter().map(|x| x.is_nonzero()).collect())
    }
}

/// Reorders `data`, stored in Fortran (column-major) order for `shape`, into C order.
pub(crate) fn fortran_to_c<T: Copy>(data: &[T], shape: &[usize]) -> Vec<T> {
    let n = data.len();
    if shape.len() < 2 || n == 0 || element_count(shape) != Some(n) {
        return data.to_vec();
    }
    // Fortran strides: the first axis is the fastest.
    let mut strides = Vec::with_capacity(shape.len());
    let mut s = 1usize;
    for &d in shape {
        strides.push(s);
        s = s.saturating_mul(d);
    }
    let mut out = Vec::with_capacity(n);
    let mut index = vec![0usize; shape.len()];
    let mut offset = 0usize;
    for _ in 0..n {
        out.push(data[offset]);
        // Advance the C-order odometer: the last axis is the fastest.
        for axis in (0..shape.len()).rev() {
            index[axis] += 1;
            offset += strides[axis];
            if index[axis] < shape[axis] {
                break;
            }
            offset -= strides[axis] * shape[axis];
            index[axis] = 0;
        }
    }
    out
}

/// Reorders `data`, stored in C order for `shape`, into Fortran (column-major) order.
pub(crate) fn c_to_fortran<T: Copy>(data: &[T], shape: &[usize]) -> Vec<T> {
    let reversed: Vec<usize> = shape.iter().rev().copied().collect();
    fortran_to_c(data, &reversed)
}

// ---------------------------------------------------------------------------------------
// Reading
// ---------------------------------------------------------------------------------------

const LOCAL_SIG: u32 = 0x0403_4b50;
const CENTRAL_SIG: u32 = 0x0201_4b50;
const EOCD_SIG: u32 = 0x0605_4b50;
const ZIP64_EOCD_SIG: u32 = 0x0606_4b50;
const ZIP64_LOCATOR_SIG: u32 = 0x0706_4b50;
const EOCD_LEN: usize = 22;
const NPY_MAGIC: &[u8; 6] = b"\x93NUMPY";

fn u16_at(b: &[u8], at: usize) -> Option<u16> {
    Some(u16::from_le_bytes(
        b.get(at..at.checked_add(2)?)?.try_into().ok()?,
    ))
}

fn u32_at(b: &[u8], at: usize) -> Option<u32> {
    Some(u32::from_le_bytes(
        b.get(at..at.checked_add(4)?)?.try_into().ok()?,
    ))
}

fn u64_at(b: &[u8], at: usize) -> Option<u64> {
    Some(u64::from_le_bytes(
        b.get(at..at.checked_add(8)?)?.try_into().ok()?,
    ))
}

fn to_usize(v: u64, what: &str) -> std::result::Result<usize, String> {
    usize::try_from(v).map_err(|_| format!("{what} {v} does not fit this platform's address space"))
}

/// One central-directory entry.
#[derive(Debug)]
struct Entry {
    name: String,
    raw_name: Vec<u8>,
    flags: u16,
    method: u16,
    crc: u32,
    compressed_size: u64,
    size: u64,
    local_offset: u64,
}

/// Where the central directory lies, from the (ZIP64) end-of-central-directory record.
struct Directory {
    offset: usize,
    size: usize,
    entries: u64,
    /// Where the directory must end (start of the ZIP64 EOCD record or of the EOCD).
    limit: usize,
}

fn find_directory(b: &[u8]) -> std::result::Result<Directory, String> {
    const NOT_ZIP: &str = "not a zip archive (no end-of-central-directory record); \
                           .npz files are zip archives as written by np.savez";
    if b.len() < EOCD_LEN {
        return Err(format!(
            "{NOT_ZIP}; the file is only {} bytes long",
            b.len()
        ));
    }
    let last = b.len() - EOCD_LEN;
    let first = last.saturating_sub(usize::from(u16::MAX));
    let mut exact = None;
    let mut fallback = None;
    for pos in (first..=last).rev() {
        if u32_at(b, pos) != Some(EOCD_SIG) {
            continue;
        }
        let comment = usize::from(u16_at(b, pos + 20).unwrap_or(u16::MAX));
        if pos + EOCD_LEN + comment == b.len() {
            exact = Some(pos);
            break;
        }
        if fallback.is_none() && pos + EOCD_LEN + comment <= b.len() {
            fallback = Some(pos);
        }
    }
    let eocd = exact.or(fallback).ok_or_else(|| NOT_ZIP.to_owned())?;
    let field16 = |at: usize| u16_at(b, eocd + at).unwrap_or(0);
    let field32 = |at: usize| u32_at(b, eocd + at).unwrap_or(0);
    if field16(4) != 0 || field16(6) != 0 {
        return Err("multi-volume (split) zip archives are not supported".to_owned());
    }
    let mut entries = u64::from(field16(10));
    let mut size = u64::from(field32(12));
    let mut offset = u64::from(field32(16));
    let mut limit = eocd;

    // ZIP64 end-of-central-directory locator, just before the EOCD.
    if eocd >= 20 && u32_at(b, eocd - 20) == Some(ZIP64_LOCATOR_SIG) {
        let loc = eocd - 20;
        let record = u64_at(b, loc + 8).unwrap_or(u64::MAX);
        let record = usize::try_from(record)
            .ok()
            .filter(|&r| r < loc)
            .ok_or_else(|| {
                format!("ZIP64 end-of-central-directory locator points to offset {record}, outside the file")
            })?;
        if u32_at(b, record) != Some(ZIP64_EOCD_SIG) {
            return Err(format!(
                "no ZIP64 end-of-central-directory record at offset {record}, where the locator points"
            ));
        }
        let read = |at: usize| {
            u64_at(b, record + at)
                .filter(|_| record + 56 <= loc)
                .ok_or_else(|| "ZIP64 end-of-central-directory record is truncated".to_owned())
        };
        let disks = u32_at(b, record + 16).unwrap_or(0) | u32_at(b, record + 20).unwrap_or(0);
        if disks != 0 {
            return Err("multi-volume (split) zip archives are not supported".to_owned());
        }
        entries = read(32)?;
        size = read(40)?;
        offset = read(48)?;
        limit = record;
    }
    let offset = to_usize(offset, "central directory offset")?;
    let size = to_usize(size, "central directory size")?;
    match offset.checked_add(size) {
        Some(end) if end <= limit => Ok(Directory {
            offset,
            size,
            entries,
            limit,
        }),
        _ => Err(format!(
            "central directory ({size} bytes at offset {offset}) lies outside the file \
             (it must end by byte {limit}); the file is truncated or corrupt"
        )),
    }
}

fn read_directory(b: &[u8]) -> std::result::Result<Vec<Entry>, String> {
    let dir = find_directory(b)?;
    let end = dir.offset + dir.size;
    debug_assert!(end <= dir.limit);
    let mut pos = dir.offset;
    let mut entries = Vec::new();
    while pos < end {
        let truncated = || format!("central directory entry at byte {pos} is truncated");
        if u32_at(b, pos) != Some(CENTRAL_SIG) {
            return Err(format!(
                "bad central directory entry at byte {pos} (wrong signature); the file is corrupt"
            ));
        }
        let field16 = |at: usize| u16_at(b, pos + at).ok_or_else(truncated);
        let field32 = |at: usize| u32_at(b, pos + at).ok_or_else(truncated);
        let flags = field16(8)?;
        let method = field16(10)?;
        let crc = field32(16)?;
        let compressed32 = field32(20)?;
        let size32 = field32(24)?;
        let name_len = usize::from(field16(28)?);
        let extra_len = usize::from(field16(30)?);
        let comment_len = usize::from(field16(32)?);
        let offset32 = field32(42)?;
        let name_start = pos + 46;
        let extra_start = name_start + name_len;
        let next = extra_start + extra_len + comment_len;
        if next > end {
            return Err(truncated());
        }
        let raw_name = b[name_start..extra_start].to_vec();
        let extra = &b[extra_start..extra_start + extra_len];
        let name = String::from_utf8_lossy(&raw_name).into_owned();

        let mut size = u64::from(size32);
        let mut compressed_size = u64::from(compressed32);
        let mut local_offset = u64::from(offset32);
        if size32 == u32::MAX || compressed32 == u32::MAX || offset32 == u32::MAX {
            let z = zip64_field(extra).ok_or_else(|| {
                format!(
                    "member `{name}` has 32-bit fields set to 0xFFFFFFFF but no ZIP64 extra field"
                )
            })?;
            let mut at = 0;
            let mut take = |v: &mut u64| -> std::result::Result<(), String> {
                *v = u64_at(z, at)
                    .ok_or_else(|| format!("member `{name}`: ZIP64 extra field is too short"))?;
                at += 8;
                Ok(())
            };
            if size32 == u32::MAX {
                take(&mut size)?;
            }
            if compressed32 == u32::MAX {
                take(&mut compressed_size)?;
            }
            if offset32 == u32::MAX {
                take(&mut local_offset)?;
            }
        }
        entries.push(Entry {
            name,
            raw_name,
            flags,
            method,
            crc,
            compressed_size,
            size,
            local_offset,
        });
        pos = next;
    }
    if entries.len() as u64 != dir.entries {
        return Err(format!(
            "central directory holds {} entries but the end record says {}; the file is corrupt",
            entries.len(),
            dir.entries
        ));
    }
    Ok(entries)
}

/// The data of the ZIP64 extended-information extra field (header id 0x0001).
fn zip64_field(extra: &[u8]) -> Option<&[u8]> {
    let mut pos = 0;
    while pos + 4 <= extra.len() {
        let id = u16_at(extra, pos)?;
        let len = usize::from(u16_at(extra, pos + 2)?);
        let data = extra.get(pos + 4..pos + 4 + len)?;
        if id == 0x0001 {
            return Some(data);
        }
        pos += 4 + len;
    }
    None
}

fn method_name(method: u16) -> &'static str {
    match method {
        1 => "shrink",
        6 => "implode",
        9 => "deflate64",
        12 => "bzip2",
        14 => "lzma",
        93 => "zstandard",
        95 => "xz",
        99 => "AES encryption",
        _ => "unknown",
    }
}

/// The uncompressed, CRC-checked bytes of one member.
fn member_data<'a>(b: &'a [u8], e: &Entry) -> std::result::Result<Cow<'a, [u8]>, String> {
    let name = &e.name;
    if e.flags & 0x0001 != 0 {
        return Err(format!("member `{name}` is encrypted"));
    }
    let local = to_usize(e.local_offset, "local header offset")?;
    if u32_at(b, local) != Some(LOCAL_SIG) {
        return Err(format!(
            "member `{name}`: no local file header at offset {local} (wrong signature); \
             the file is truncated or corrupt"
        ));
    }
    let truncated = || format!("member `{name}`: local file header at offset {local} is truncated");
    let name_len = usize::from(u16_at(b, local + 26).ok_or_else(truncated)?);
    let extra_len = usize::from(u16_at(b, local + 28).ok_or_else(truncated)?);
    let local_name = b
        .get(local + 30..local + 30 + name_len)
        .ok_or_else(truncated)?;
    if local_name != e.raw_name.as_slice() {
        return Err(format!(
            "member `{name}`: the local header names it `{}`; the file is corrupt",
            String::from_utf8_lossy(local_name)
        ));
    }
    let start = local + 30 + name_len + extra_len;
    let csize = to_usize(e.compressed_size, "compressed size")?;
    let raw = start
        .checked_add(csize)
        .and_then(|end| b.get(start..end))
        .ok_or_else(|| {
            format!(
                "member `{name}`: its {csize} bytes of data at offset {start} run past the end \
                 of the file ({} bytes); the file is truncated",
                b.len()
            )
        })?;
    let size = to_usize(e.size, "uncompressed size")?;
    let data: Cow<'a, [u8]> = match e.method {
        0 => {
            if csize != size {
                return Err(format!(
                    "member `{name}` is stored uncompressed but its sizes differ \
                     ({csize} stored, {size} uncompressed)"
                ));
            }
            Cow::Borrowed(raw)
        }
        8 => {
            // Never trust the claimed size for the allocation: grow with the real output.
            let mut out = Vec::with_capacity(size.min(raw.len().saturating_mul(8)));
            flate2::read::DeflateDecoder::new(raw)
                .take(e.size.saturating_add(1))
                .read_to_end(&mut out)
                .map_err(|err| format!("member `{name}`: corrupt deflate stream: {err}"))?;
            if out.len() != size {
                return Err(format!(
                    "member `{name}` inflates to {}{} bytes but the directory says {size}; \
                     the file is corrupt",
                    if out.len() > size { "more than " } else { "" },
                    out.len().min(size)
                ));
            }
            Cow::Owned(out)
        }
        m => {
            return Err(format!(
                "member `{name}` uses compression method {m} ({}); only 0 (stored) and \
                 8 (deflate) are supported, as numpy writes",
                method_name(m)
            ));
        }
    };
    let crc = crc32fast::hash(&data);
    if crc != e.crc {
        return Err(format!(
            "member `{name}`: CRC-32 mismatch (directory says {:#010x}, data has {crc:#010x}); \
             the file is corrupt",
            e.crc
        ));
    }
    Ok(data)
}

/// Raw member names and uncompressed bytes of a zip archive, in directory order.
#[cfg(test)]
fn read_members(b: &[u8]) -> std::result::Result<Vec<(String, Vec<u8>)>, String> {
    read_directory(b)?
        .iter()
        .map(|e| Ok((e.name.clone(), member_data(b, e)?.into_owned())))
        .collect()
}

/// Whether a directory entry is a folder rather than a member.
fn is_directory(e: &Entry) -> bool {
    e.name.ends_with('/') && e.size == 0
}

/// A member's array name: its name without ".npy".
fn member_key(name: &str) -> &str {
    name.strip_suffix(".npy").unwrap_or(name)
}

/// The arrays of an archive whose key (the member name without ".npy") `wanted` accepts;
/// the other members are not inflated.
fn parse_archive(
    b: &[u8],
    wanted: &dyn Fn(&str) -> bool,
) -> std::result::Result<BTreeMap<String, NpyArray>, String> {
    let mut arrays = BTreeMap::new();
    for e in read_directory(b)? {
        if is_directory(&e) || !wanted(member_key(&e.name)) {
            continue;
        }
        let data = member_data(b, &e)?;
        let key = match e.name.strip_suffix(".npy") {
            Some(key) => key.to_owned(),
            // np.load reads any member that starts with the .npy magic as an array.
            None if data.starts_with(NPY_MAGIC) => e.name.clone(),
            None => {
                tracing::debug!(member = %e.name, "skipping non-.npy member of an .npz archive");
                continue;
            }
        };
        let array = parse_npy(&data).map_err(|err| format!("member `{}`: {err}", e.name))?;
        if arrays.insert(key.clone(), array).is_some() {
            return Err(format!("the archive holds array `{key}` twice"));
        }
    }
    Ok(arrays)
}

/// All arrays of an archive, keyed by member name without ".npy" (numpy's `np.load(f).files`).
///
/// Errors: [`Error::Io`] when the file cannot be read, [`Error::Format`] (naming the file
/// and the member) for anything that is not a valid archive of supported `.npy` arrays.
pub fn read_npz(path: &Path) -> Result<BTreeMap<String, NpyArray>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    parse_archive(&bytes, &|_| true).map_err(|reason| Error::format(path, reason))
}

/// The arrays named in `names` (without ".npy"), the other members left compressed: a
/// shard's small arrays without inflating its patches. An archive without one of them is
/// an [`Error::Format`] that names it and lists the arrays the archive does hold.
pub fn read_npz_arrays(path: &Path, names: &[&str]) -> Result<BTreeMap<String, NpyArray>> {
    let bytes = std::fs::read(path).map_err(|e| Error::io(path, e))?;
    let arrays = parse_archive(&bytes, &|key| names.contains(&key))
        .map_err(|reason| Error::format(path, reason))?;
    if let Some(missing) = names.iter().find(|n| !arrays.contains_key(**n)) {
        let held = archive_keys(&bytes);
        return Err(Error::format(
            path,
            format!(
                "the archive has no array `{missing}`; it holds: {}",
                if held.is_empty() {
                    "nothing".to_owned()
                } else {
                    held.join(", ")
                }
            ),
        ));
    }
    Ok(arrays)
}

/// The keys of an archive's members (names without ".npy"), sorted, directory entries
/// left out.
fn archive_keys(b: &[u8]) -> Vec<String> {
    let mut keys: Vec<String> = read_directory(b)
        .map(|d| {
            d.iter()
                .filter(|e| !is_directory(e))
                .map(|e| member_key(&e.name).to_owned())
                .collect()
        })
        .unwrap_or_default();
    keys.sort();
    keys
}

/// One array of an archive, by name (without ".npy"); an archive without it is an
/// [`Error::Format`] that lists the arrays it does hold.
pub fn read_npz_array(path: &Path, name: &str) -> Result<NpyArray> {
    read_npz_arrays(path, &[name])?
        .remove(name)
        .ok_or_else(|| Error::format(path, format!("the archive has no array `{name}`")))
}

// ---------------------------------------------------------------------------------------
// .npy headers
// ---------------------------------------------------------------------------------------

/// A Python literal, as far as `.npy` headers use them.
#[derive(Debug)]
enum Lit {
    Str(String),
    Bool(bool),
    Int(u64),
    None,
    Tuple(Vec<Lit>),
    List(Vec<Lit>),
    Dict(Vec<(Lit, Lit)>),
}

struct LitParser {
    chars: Vec<char>,
    pos: usize,
}

impl LitParser {
    fn peek(&mut self) -> Option<char> {
        while self.chars.get(self.pos).is_some_and(|c| c.is_whitespace()) {
            self.pos += 1;
        }
        self.chars.get(self.pos).copied()
    }

    fn expect(&mut self, c: char) -> std::result::Result<(), String> {
        match self.peek() {
            Some(got) if got == c => {
                self.pos += 1;
                Ok(())
            }
            Some(got) => Err(format!("expected `{c}` but found `{got}`")),
            None => Err(format!("expected `{c}` but the header ended")),
        }
    }

    fn parse(&mut self, depth: usize) -> std::result::Result<Lit, String> {
        if depth > 16 {
            return Err("nested too deeply".to_owned());
        }
        match self.peek() {
            None => Err("unexpected end".to_owned()),
            Some('{') => {
                self.pos += 1;
                let mut items = Vec::new();
                loop {
                    if self.peek() == Some('}') {
                        self.pos += 1;
                        return Ok(Lit::Dict(items));
                    }
                    let key = self.parse(depth + 1)?;
                    self.expect(':')?;
                    let value = self.parse(depth + 1)?;
                    items.push((key, value));
                    match self.peek() {
                        Some(',') => self.pos += 1,
                        Some('}') => {}
                        other => return Err(format!("expected `,` or `}}`, found {other:?}")),
                    }
                }
            }
            Some(open @ ('(' | '[')) => {
                self.pos += 1;
                let close = if open == '(' { ')' } else { ']' };
                let mut items = Vec::new();
                loop {
                    if self.peek() == Some(close) {
                        self.pos += 1;
                        return Ok(if open == '(' {
                            Lit::Tuple(items)
                        } else {
                            Lit::List(items)
                        });
                    }
                    items.push(self.parse(depth + 1)?);
                    match self.peek() {
                        Some(',') => self.pos += 1,
                        Some(c) if c == close => {}
                        other => return Err(format!("expected `,` or `{close}`, found {other:?}")),
                    }
                }
            }
            Some(quote @ ('\'' | '"')) => {
                self.pos += 1;
                let mut s = String::new();
                loop {
                    let c = *self
                        .chars
                        .get(self.pos)
                        .ok_or_else(|| "unterminated string".to_owned())?;
                    self.pos += 1;
                    if c == quote {
                        return Ok(Lit::Str(s));
                    }
                    if c == '\\' {
                        let escaped = *self
                            .chars
                            .get(self.pos)
                            .ok_or_else(|| "unterminated string".to_owned())?;
                        self.pos += 1;
                        s.push(escaped);
                    } else {
                        s.push(c);
                    }
                }
            }
            Some(c) if c.is_ascii_digit() => {
                let mut v: u64 = 0;
                while let Some(d) = self.chars.get(self.pos).and_then(|c| c.to_digit(10)) {
                    v = v
                        .checked_mul(10)
                        .and_then(|v| v.checked_add(u64::from(d)))
                        .ok_or_else(|| "integer too large".to_owned())?;
                    self.pos += 1;
                }
                // Python 2 wrote long integers as `3L`.
                if matches!(self.chars.get(self.pos), Some('L' | 'l')) {
                    self.pos += 1;
                }
                Ok(Lit::Int(v))
            }
            Some(c) if c.is_alphabetic() => {
                let start = self.pos;
                while self
                    .chars
                    .get(self.pos)
                    .is_some_and(|c| c.is_alphanumeric())
                {
                    self.pos += 1;
                }
                let word: String = self.chars[start..self.pos].iter().collect();
                match word.as_str() {
                    "True" => Ok(Lit::Bool(true)),
                    "False" => Ok(Lit::Bool(false)),
                    "None" => Ok(Lit::None),
                    _ => Err(format!("unexpected `{word}`")),
                }
            }
            Some(c) => Err(format!("unexpected `{c}`")),
        }
    }
}

/// Element types the reader decodes.
#[derive(Clone, Copy, Debug)]
enum Dtype {
    F32,
    F64,
    Bool,
    U8,
    I8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
}

impl Dtype {
    fn size(self) -> usize {
        match self {
            Dtype::Bool | Dtype::U8 | Dtype::I8 => 1,
            Dtype::I16 | Dtype::U16 => 2,
            Dtype::F32 | Dtype::I32 | Dtype::U32 => 4,
            Dtype::F64 | Dtype::I64 | Dtype::U64 => 8,
        }
    }
}

const SUPPORTED_DTYPES: &str = "<f4 <f8 |b1 |u1 |i1 <i2 <u2 <i4 <u4 <i8 <u8 (or big-endian >)";

/// Parses a dtype string; returns the type and whether it is big-endian.
fn parse_descr(descr: &str) -> std::result::Result<(Dtype, bool), String> {
    let unsupported = || format!("unsupported dtype '{descr}' (supported: {SUPPORTED_DTYPES})");
    let mut chars = descr.chars();
    let order = chars.next().ok_or_else(unsupported)?;
    let code = chars.as_str();
    let dtype = match code {
        "f4" => Dtype::F32,
        "f8" => Dtype::F64,
        "b1" => Dtype::Bool,
        "u1" => Dtype::U8,
        "i1" => Dtype::I8,
        "i2" => Dtype::I16,
        "u2" => Dtype::U16,
        "i4" => Dtype::I32,
        "u4" => Dtype::U32,
        "i8" => Dtype::I64,
        "u8" => Dtype::U64,
        _ if code.starts_with('O') => {
            return Err(format!(
                "dtype '{descr}' holds pickled Python objects, which are not supported"
            ));
        }
        _ => return Err(unsupported()),
    };
    let big = match order {
        '<' => false,
        '>' => true,
        '=' => cfg!(target_endian = "big"),
        '|' if dtype.size() == 1 => false,
        '|' => {
            return Err(format!(
                "dtype '{descr}': byte order '|' is only valid for one-byte types"
            ));
        }
        _ => return Err(unsupported()),
    };
    Ok((dtype, big))
}

fn decode<T, const N: usize>(
    data: &[u8],
    big: bool,
    le: fn([u8; N]) -> T,
    be: fn([u8; N]) -> T,
) -> Vec<T> {
    data.chunks_exact(N)
        .map(|chunk| {
            let mut a = [0u8; N];
            a.copy_from_slice(chunk);
            if big { be(a) } else { le(a) }
        })
        .collect()
}

fn decode_data(dtype: Dtype, big: bool, d: &[u8]) -> NpyData {
    match dtype {
        Dtype::F32 => NpyData::F32(decode(d, big, f32::from_le_bytes, f32::from_be_bytes)),
        Dtype::F64 => NpyData::F64(decode(d, big, f64::from_le_bytes, f64::from_be_bytes)),
        Dtype::Bool => NpyData::Bool(d.iter().map(|&b| b != 0).collect()),
        Dtype::U8 => NpyData::U8(d.to_vec()),
        Dtype::I8 => NpyData::I8(decode(d, big, i8::from_le_bytes, i8::from_be_bytes)),
        Dtype::I16 => NpyData::I16(decode(d, big, i16::from_le_bytes, i16::from_be_bytes)),
        Dtype::U16 => NpyData::U16(decode(d, big, u16::from_le_bytes, u16::from_be_bytes)),
        Dtype::I32 => NpyData::I32(decode(d, big, i32::from_le_bytes, i32::from_be_bytes)),
        Dtype::U32 => NpyData::U32(decode(d, big, u32::from_le_bytes, u32::from_be_bytes)),
        Dtype::I64 => NpyData::I64(decode(d, big, i64::from_le_bytes, i64::from_be_bytes)),
        Dtype::U64 => NpyData::U64(decode(d, big, u64::from_le_bytes, u64::from_be_bytes)),
    }
}

/// Parses one `.npy` file held in memory.
pub(crate) fn parse_npy(b: &[u8]) -> std::result::Result<NpyArray, String> {
    if b.len() < 10 || !b.starts_with(NPY_MAGIC) {
        return Err("not a .npy array (no \\x93NUMPY magic)".to_owned());
    }
    let (major, minor) = (b[6], b[7]);
    let (header_len, header_start) = match major {
        1 => (u16_at(b, 8).map(usize::from), 10),
        2 | 3 => (u32_at(b, 8).and_then(|n| usize::try_from(n).ok()), 12),
        _ => {
            return Err(format!(
                ".npy format version {major}.{minor} is not supported (1.0, 2.0 and 3.0 are)"
            ));
        }
    };
    let header_len = header_len.ok_or_else(|| "truncated .npy header".to_owned())?;
    let data_start = header_start + header_len;
    let header = b.get(header_start..data_start).ok_or_else(|| {
        format!(
            ".npy header claims {header_len} bytes but the array is only {} bytes",
            b.len()
        )
    })?;
    let chars: Vec<char> = if major == 3 {
        std::str::from_utf8(header)
            .map_err(|_| ".npy 3.0 header is not UTF-8".to_owned())?
            .chars()
            .collect()
    } else {
        // Versions 1 and 2 use latin-1.
        header.iter().map(|&c| char::from(c)).collect()
    };
    let header_text = || String::from_iter(chars.iter()).trim_end().to_owned();
    let mut parser = LitParser {
        chars: chars.clone(),
        pos: 0,
    };
    let lit = parser
        .parse(0)
        .map_err(|e| format!("cannot parse the .npy header {:?}: {e}", header_text()))?;
    let Lit::Dict(items) = lit else {
        return Err(format!(".npy header {:?} is not a dict", header_text()));
    };
    let (mut descr, mut fortran, mut shape) = (None, None, None);
    for (key, value) in items {
        match (key, value) {
            (Lit::Str(k), v) if k == "descr" => descr = Some(v),
            (Lit::Str(k), Lit::Bool(f)) if k == "fortran_order" => fortran = Some(f),
            (Lit::Str(k), Lit::Tuple(dims)) if k == "shape" => shape = Some(dims),
            (k, v) => {
                return Err(format!(
                    ".npy header {:?} has an unexpected entry {k:?}: {v:?}",
                    header_text()
                ));
            }
        }
    }
    let (Some(descr), Some(fortran), Some(shape)) = (descr, fortran, shape) else {
        return Err(format!(
            ".npy header {:?} lacks one of 'descr', 'fortran_order' and 'shape'",
            header_text()
        ));
    };
    let descr = match descr {
        Lit::Str(s) => s,
        Lit::List(fields) => {
            return Err(format!(
                "structured (record) dtypes ({} fields) are not supported",
                fields.len()
            ));
        }
        other => return Err(format!("bad dtype {other:?} in the .npy header")),
    };
    let (dtype, big) = parse_descr(&descr)?;
    let shape = shape
        .into_iter()
        .map(|d| match d {
            Lit::Int(n) => usize::try_from(n).map_err(|_| format!("dimension {n} is too large")),
            other => Err(format!("bad dimension {other:?} in the .npy shape")),
        })
        .collect::<std::result::Result<Vec<usize>, String>>()?;
    let data = &b[data_start..];
    let needed = element_count(&shape)
        .and_then(|n| n.checked_mul(dtype.size()))
        .ok_or_else(|| format!("shape {} is impossibly large", shape_repr(&shape)))?;
    if data.len() < needed {
        return Err(format!(
            "array data is truncated: shape {} of '{descr}' needs {needed} bytes but only {} follow the header",
            shape_repr(&shape),
            data.len()
        ));
    }
    if data.len() > needed {
        return Err(format!(
            "{} unexpected bytes follow the {needed} bytes of array data (shape {} of '{descr}')",
            data.len() - needed,
            shape_repr(&shape)
        ));
    }
    let mut values = decode_data(dtype, big, data);
    if fortran && shape.len() > 1 {
        values = map_data!(values, v => fortran_to_c(&v, &shape));
    }
    Ok(NpyArray {
        shape,
        data: values,
    })
}

// ---------------------------------------------------------------------------------------
// Writing
// ---------------------------------------------------------------------------------------

/// Bytes of a `.npy` file (format 1.0, or 2.0 if the header needs it), exactly as
/// `np.save` writes a C-contiguous array.
pub(crate) fn encode_npy(array: &NpyArray) -> Vec<u8> {
    // Keys sorted as numpy does, each entry followed by ", ".
    let mut header = format!(
        "{{'descr': '{}', 'fortran_order': False, 'shape': {}, }}",
        array.descr(),
        shape_repr(&array.shape)
    );
    // numpy leaves room to grow the first axis in place (GROWTH_AXIS_MAX_DIGITS = 21).
    if let Some(first) = array.shape.first() {
        let digits = first.to_string().len();
        header.push_str(&" ".repeat(21usize.saturating_sub(digits)));
    }
    let text_len = header.len() + 1; // + '\n'
    let (major, prefix_len) = if 10 + text_len + 64 <= usize::from(u16::MAX) {
        (1u8, 10)
    } else {
        (2u8, 12)
    };
    let pad = 64 - (prefix_len + text_len) % 64;
    let header_len = text_len + pad;
    let mut out =
        Vec::with_capacity(prefix_len + header_len + array.len() * array.data.item_size());
    out.extend_from_slice(NPY_MAGIC);
    out.extend_from_slice(&[major, 0]);
    if major == 1 {
        out.extend_from_slice(&(header_len as u16).to_le_bytes());
    } else {
        out.extend_from_slice(&(header_len as u32).to_le_bytes());
    }
    out.extend_from_slice(header.as_bytes());
    out.extend(std::iter::repeat_n(b' ', pad));
    out.push(b'\n');
    with_data!(&array.data, v => {
        for &x in v {
            x.put_le(&mut out);
        }
    });
    out
}

/// MS-DOS date of 1980-01-01 (time 00:00 is 0).
const DOS_DATE_1980: u16 = (1 << 5) | 1;
/// Version 2.0 of the zip specification (deflate), made on Unix, as Python's zipfile writes.
const VERSION_MADE_BY: u16 = (3 << 8) | 20;
const VERSION_NEEDED: u16 = 20;
/// `-rw-------`, which Python's `ZipFile.open(name, "w")` gives members.
const EXTERNAL_ATTR: u32 = 0o600 << 16;

struct Written {
    name: Vec<u8>,
    flags: u16,
    method: u16,
    crc: u32,
    compressed_size: u32,
    size: u32,
    offset: u32,
}

fn zip_u32(v: usize, what: impl FnOnce() -> String) -> Result<u32> {
    u32::try_from(v)
        .ok()
        .filter(|&v| v != u32::MAX)
        .ok_or_else(|| {
            Error::invalid_argument(
                "arrays",
                format!(
                    "{}: this writer does not write ZIP64 archives (4 GiB or more)",
                    what()
                ),
            )
        })
}

fn write_archive(
    out: &mut impl Write,
    path: &Path,
    arrays: &[(&str, &NpyArray)],
    level: Option<u32>,
) -> Result<()> {
    let io = |e| Error::io(path, e);
    let mut offset = 0usize;
    let mut written = Vec::with_capacity(arrays.len());
    for (key, array) in arrays {
        let name = format!("{key}.npy").into_bytes();
        let npy = encode_npy(array);
        let size = zip_u32(npy.len(), || {
            format!("array `{key}` is {} bytes", npy.len())
        })?;
        let crc = crc32fast::hash(&npy);
        let (method, body) = if let Some(level) = level {
            let mut enc = flate2::write::DeflateEncoder::new(
                Vec::with_capacity(npy.len() / 2),
                flate2::Compression::new(level.min(9)),
            );
            enc.write_all(&npy).map_err(io)?;
            (8u16, enc.finish().map_err(io)?)
        } else {
            (0u16, npy)
        };
        let compressed_size = zip_u32(body.len(), || {
            format!("array `{key}` compresses to {} bytes", body.len())
        })?;
        let flags: u16 = if key.is_ascii() { 0 } else { 0x0800 }; // bit 11: UTF-8 name
        let w = Written {
            offset: zip_u32(offset, || format!("the archive grows past {offset} bytes"))?,
            name,
            flags,
            method,
            crc,
            compressed_size,
            size,
        };
        let mut header = Vec::with_capacity(30 + w.name.len());
        header.extend_from_slice(&LOCAL_SIG.to_le_bytes());
        header.extend_from_slice(&VERSION_NEEDED.to_le_bytes());
        header.extend_from_slice(&w.flags.to_le_bytes());
        header.extend_from_slice(&w.method.to_le_bytes());
        header.extend_from_slice(&0u16.to_le_bytes()); // time 00:00:00
        header.extend_from_slice(&DOS_DATE_1980.to_le_bytes());
        header.extend_from_slice(&w.crc.to_le_bytes());
        header.extend_from_slice(&w.compressed_size.to_le_bytes());
        header.extend_from_slice(&w.size.to_le_bytes());
        header.extend_from_slice(&(w.name.len() as u16).to_le_bytes());
        header.extend_from_slice(&0u16.to_le_bytes()); // no extra field
        header.extend_from_slice(&w.name);
        out.write_all(&header).map_err(io)?;
        out.write_all(&body).map_err(io)?;
        offset += header.len() + body.len();
        written.push(w);
    }
    let directory_offset = zip_u32(offset, || format!("the archive grows past {offset} bytes"))?;
    let mut directory = Vec::new();
    for w in &written {
        directory.extend_from_slice(&CENTRAL_SIG.to_le_bytes());
        directory.extend_from_slice(&VERSION_MADE_BY.to_le_bytes());
        directory.extend_from_slice(&VERSION_NEEDED.to_le_bytes());
        directory.extend_from_slice(&w.flags.to_le_bytes());
        directory.extend_from_slice(&w.method.to_le_bytes());
        directory.extend_from_slice(&0u16.to_le_bytes());
        directory.extend_from_slice(&DOS_DATE_1980.to_le_bytes());
        directory.extend_from_slice(&w.crc.to_le_bytes());
        directory.extend_from_slice(&w.compressed_size.to_le_bytes());
        directory.extend_from_slice(&w.size.to_le_bytes());
        directory.extend_from_slice(&(w.name.len() as u16).to_le_bytes());
        directory.extend_from_slice(&0u16.to_le_bytes()); // extra
        directory.extend_from_slice(&0u16.to_le_bytes()); // comment
        directory.extend_from_slice(&0u16.to_le_bytes()); // disk
        directory.extend_from_slice(&0u16.to_le_bytes()); // internal attributes
        directory.extend_from_slice(&EXTERNAL_ATTR.to_le_bytes());
        directory.extend_from_slice(&w.offset.to_le_bytes());
        directory.extend_from_slice(&w.name);
    }
    let directory_size = zip_u32(directory.len(), || {
        format!("the central directory is {} bytes", directory.len())
    })?;
    zip_u32(offset + directory.len(), || {
        format!("the archive grows past {offset} bytes")
    })?;
    let count = written.len() as u16; // checked by the caller
    directory.extend_from_slice(&EOCD_SIG.to_le_bytes());
    directory.extend_from_slice(&0u16.to_le_bytes());
    directory.extend_from_slice(&0u16.to_le_bytes());
    directory.extend_from_slice(&count.to_le_bytes());
    directory.extend_from_slice(&count.to_le_bytes());
    directory.extend_from_slice(&directory_size.to_le_bytes());
    directory.extend_from_slice(&directory_offset.to_le_bytes());
    directory.extend_from_slice(&0u16.to_le_bytes()); // comment length
    out.write_all(&directory).map_err(io)?;
    out.flush().map_err(io)
}

/// Writes an archive the way `np.savez` (compressed = false) / `np.savez_compressed` (true)
/// would; members in the order given.
///
/// Output bytes are a pure function of the inputs (fixed timestamps 1980-01-01 00:00, no
/// extra fields, fixed deflate level), so the same arrays always write byte-identical
/// files. Members are named `<name>.npy` and hold `.npy` format 1.0 arrays in C order.
///
/// Errors: [`Error::InvalidArgument`] for duplicate or overlong names, arrays whose shape
/// does not match their data, more than 65535 arrays, or an archive or member of 4 GiB or
/// more (which would need ZIP64); [`Error::Io`] when the file cannot be written. A file
/// left half-written by an error is removed.
pub fn write_npz(path: &Path, arrays: &[(&str, &NpyArray)], compressed: bool) -> Result<()> {
    write_npz_with_level(path, arrays, compressed.then_some(6))
}

/// [`write_npz`] with a choice of deflate level (0–9, `None` = stored): level 1 writes
/// large label arrays several times faster than numpy's 6 for slightly larger files.
pub fn write_npz_with_level(
    path: &Path,
    arrays: &[(&str, &NpyArray)],
    level: Option<u32>,
) -> Result<()> {
    if arrays.len() >= usize::from(u16::MAX) {
        return Err(Error::invalid_argument(
            "arrays",
            format!(
                "{} arrays is more than a zip archive without ZIP64 holds",
                arrays.len()
            ),
        ));
    }
    let mut seen = BTreeSet::new();
    for (name, array) in arrays {
        if !seen.insert(*name) {
            return Err(Error::invalid_argument(
                "arrays",
                format!("array name `{name}` is given twice"),
            ));
        }
        if name.len() + 4 > usize::from(u16::MAX) {
            return Err(Error::invalid_argument(
                "arrays",
                format!(
                    "array name of {} bytes is too long for a zip member",
                    name.len()
                ),
            ));
        }
        let count = element_count(&array.shape);
        if count != Some(array.len()) {
            return Err(Error::invalid_argument(
                "arrays",
                format!(
                    "array `{name}` has shape {} but holds {} elements",
                    shape_repr(&array.shape),
                    array.len()
                ),
            ));
        }
        let bytes = array.len().checked_mul(array.data.item_size());
        if bytes.is_none_or(|b| b >= u32::MAX as usize - 1024) {
            return Err(Error::invalid_argument(
                "arrays",
                format!(
                    "array `{name}` is 4 GiB or more, which needs ZIP64; this writer does not write ZIP64 archives"
                ),
            ));
        }
    }
    let file = File::create(path).map_err(|e| Error::io(path, e))?;
    let mut out = BufWriter::new(file);
    let result = write_archive(&mut out, path, arrays, level);
    drop(out);
    if result.is_err() {
        // Best effort: never leave a broken archive behind.
        let _ = std::fs::remove_file(path);
    }
    result
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::test_util::assert_format_error;

    fn fixture(name: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/fixtures")
            .join(name)
    }

    fn all_dtypes() -> Vec<(&'static str, NpyArray)> {
        let arr = |shape: Vec<usize>, data: NpyData| NpyArray::new(shape, data).expect("valid");
        vec![
            (
                "f32",
                arr(
                    vec![2, 3, 4],
                    NpyData::F32((0..24).map(|i| i as f32 * 0.1 - 1.0).collect()),
                ),
            ),
            (
                "f64",
                arr(vec![3], NpyData::F64(vec![0.5, -1.25, f64::MAX])),
            ),
            (
                "bool",
                arr(vec![5], NpyData::Bool(vec![true, false, true, true, false])),
            ),
            ("u8", arr(vec![2, 2], NpyData::U8(vec![0, 1, 254, 255]))),
            ("i32", arr(vec![2], NpyData::I32(vec![-7, i32::MAX]))),
            (
                "i64",
                arr(vec![1, 3], NpyData::I64(vec![i64::MIN, 0, 1 << 40])),
            ),
            ("i8", arr(vec![2], NpyData::I8(vec![-128, 127]))),
            ("i16", arr(vec![2], NpyData::I16(vec![-32768, 5]))),
            ("u16", arr(vec![2], NpyData::U16(vec![1, 65535]))),
            ("u32", arr(vec![1], NpyData::U32(vec![u32::MAX]))),
            ("u64", arr(vec![1], NpyData::U64(vec![u64::MAX]))),
            ("scalar", arr(vec![], NpyData::F64(vec![2.5]))),
            ("empty", arr(vec![0, 3], NpyData::F32(vec![]))),
        ]
    }

    fn write_all(path: &Path, arrays: &[(&'static str, NpyArray)], compressed: bool) {
        let refs: Vec<(&str, &NpyArray)> = arrays.iter().map(|(n, a)| (*n, a)).collect();
        write_npz(path, &refs, compressed).expect("write");
    }

    #[test]
    fn round_trip_every_dtype_stored_and_compressed() {
        let dir = tempfile::tempdir().expect("tempdir");
        let arrays = all_dtypes();
        for compressed in [false, true] {
            let path = dir.path().join(format!("all_{compressed}.npz"));
            write_all(&path, &arrays, compressed);
            let back = read_npz(&path).expect("read");
            assert_eq!(back.len(), arrays.len());
            for (name, array) in &arrays {
                assert_eq!(
                    back.get(*name),
                    Some(array),
                    "{name} (compressed: {compressed})"
                );
            }
        }
    }

    #[test]
    fn repeated_writes_are_byte_identical() {
        let dir = tempfile::tempdir().expect("tempdir");
        let arrays = all_dtypes();
        for compressed in [false, true] {
            let a = dir.path().join("a.npz");
            let b = dir.path().join("b.npz");
            write_all(&a, &arrays, compressed);
            write_all(&b, &arrays, compressed);
            let (a, b) = (std::fs::read(&a).expect("a"), std::fs::read(&b).expect("b"));
            assert_eq!(a, b, "compressed: {compressed}");
        }
    }

    #[test]
    fn members_keep_the_given_order_and_names() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("order.npz");
        let a = NpyArray::f64(vec![1], vec![1.0]).expect("a");
        let b = NpyArray::u8(vec![1], vec![2]).expect("b");
        write_npz(&path, &[("zeta", &a), ("alpha", &b)], true).expect("write");
        let bytes = std::fs::read(&path).expect("read");
        let names: Vec<String> = read_members(&bytes)
            .expect("members")
            .into_iter()
            .map(|(n, _)| n)
            .collect();
        assert_eq!(names, ["zeta.npy", "alpha.npy"]);
    }

    /// The arrays the numpy fixtures hold, generated with numpy 2.4.6 by
    ///
    /// ```text
    /// cd tog-core/tests/fixtures && /work/main/.venv/bin/python - <<'EOF'
    /// import numpy as np
    /// arrays = dict(
    ///     f32=(np.arange(24, dtype=np.float32).reshape(2, 3, 4) * np.float32(0.1) - np.float32(1.0)),
    ///     mask=np.array([True, False, True, True, False]),
    ///     f64=np.array([0.5, -1.25, 1e300]),
    ///     i64=np.array([-3, 0, 7, 2**40], dtype=np.int64),
    ///     fortran=np.asfortranarray(np.arange(6, dtype=np.float64).reshape(2, 3)),
    ///     u8=np.array([[0, 1], [254, 255]], dtype=np.uint8),
    ///     i32=np.array([-7, 2147483647], dtype=np.int32),
    ///     u16=np.array([1, 65535], dtype=np.uint16),
    ///     scalar=np.float64(2.5),
    /// )
    /// assert arrays["fortran"].flags.f_contiguous and not arrays["fortran"].flags.c_contiguous
    /// np.savez("numpy_savez.npz", **arrays)
    /// np.savez_compressed("numpy_savez_compressed.npz", **arrays)
    /// EOF
    /// ```
    fn numpy_fixture_arrays() -> BTreeMap<String, NpyArray> {
        let mut m = BTreeMap::new();
        let mut put = |name: &str, shape: Vec<usize>, data: NpyData| {
            m.insert(name.to_owned(), NpyArray::new(shape, data).expect("valid"));
        };
        // Same float32 arithmetic as numpy: multiply, round, subtract, round.
        put(
            "f32",
            vec![2, 3, 4],
            NpyData::F32((0..24).map(|i| i as f32 * 0.1f32 - 1.0f32).collect()),
        );
        put(
            "mask",
            vec![5],
            NpyData::Bool(vec![true, false, true, true, false]),
        );
        put("f64", vec![3], NpyData::F64(vec![0.5, -1.25, 1e300]));
        put("i64", vec![4], NpyData::I64(vec![-3, 0, 7, 1 << 40]));
        put(
            "fortran",
            vec![2, 3],
            NpyData::F64(vec![0.0, 1.0, 2.0, 3.0, 4.0, 5.0]),
        );
        put("u8", vec![2, 2], NpyData::U8(vec![0, 1, 254, 255]));
        put("i32", vec![2], NpyData::I32(vec![-7, i32::MAX]));
        put("u16", vec![2], NpyData::U16(vec![1, 65535]));
        put("scalar", vec![], NpyData::F64(vec![2.5]));
        m
    }

    #[test]
    fn reads_numpy_savez_and_savez_compressed() {
        let expected = numpy_fixture_arrays();
        for name in ["numpy_savez.npz", "numpy_savez_compressed.npz"] {
            let got = read_npz(&fixture(name)).expect(name);
            assert_eq!(got, expected, "{name}");
        }
        // Spot checks in numpy's own terms.
        let got = read_npz(&fixture("numpy_savez.npz")).expect("read");
        let f32s = got["f32"].to_f32();
        assert_eq!(f32s[1], -0.9f32); // arr[0, 0, 1]
        assert_eq!(got["fortran"].to_f64()[1], 1.0); // arr[0, 1] of arange(6).reshape(2, 3)
        assert_eq!(got["mask"].to_f64(), [1.0, 0.0, 1.0, 1.0, 0.0]);
        assert_eq!(got["i64"].to_bool(), [true, false, true, true]);
    }

    #[test]
    fn npy_members_match_numpy_byte_for_byte() {
        let bytes = std::fs::read(fixture("numpy_savez.npz")).expect("fixture");
        let members = read_members(&bytes).expect("members");
        let expected = numpy_fixture_arrays();
        let mut compared = 0;
        for (name, data) in members {
            let key = name.strip_suffix(".npy").expect(".npy");
            if key == "fortran" {
                continue; // numpy writes it in Fortran order, this writer in C order
            }
            assert_eq!(encode_npy(&expected[key]), data, "{key}");
            compared += 1;
        }
        assert_eq!(compared, 8);
    }

    /// Writes the files `np.load` was checked against (numpy 2.4.6), by hand, once:
    ///
    /// ```text
    /// TOG_IO_CHECK_DIR=/tmp/togcheck cargo test -p tog-core --lib io:: -- --ignored
    /// /work/main/.venv/bin/python - <<'EOF'
    /// import numpy as np
    /// for f in ["/tmp/togcheck/tog_stored.npz", "/tmp/togcheck/tog_compressed.npz"]:
    ///     z = np.load(f)
    ///     exp = dict(
    ///         f32=np.arange(24, dtype=np.float32).reshape(2, 3, 4) * np.float32(0.1) - np.float32(1.0),
    ///         f64=np.array([0.5, -1.25, np.finfo(np.float64).max]),
    ///         bool=np.array([True, False, True, True, False]),
    ///         u8=np.array([[0, 1], [254, 255]], dtype=np.uint8),
    ///         i32=np.array([-7, 2**31 - 1], dtype=np.int32),
    ///         i64=np.array([[-2**63, 0, 2**40]], dtype=np.int64),
    ///         i8=np.array([-128, 127], dtype=np.int8),
    ///         i16=np.array([-32768, 5], dtype=np.int16),
    ///         u16=np.array([1, 65535], dtype=np.uint16),
    ///         u32=np.array([2**32 - 1], dtype=np.uint32),
    ///         u64=np.array([2**64 - 1], dtype=np.uint64),
    ///         scalar=np.array(2.5),
    ///         empty=np.zeros((0, 3), dtype=np.float32),
    ///     )
    ///     assert z.files == list(exp), z.files
    ///     for k, v in exp.items():
    ///         assert z[k].dtype == v.dtype and z[k].shape == v.shape and np.array_equal(z[k], v), k
    ///     print(f, "OK:", ", ".join(f"{k} {z[k].dtype}{z[k].shape}" for k in z.files))
    /// EOF
    /// ```
    ///
    /// printed `/tmp/togcheck/tog_stored.npz OK: f32 float32(2, 3, 4), f64 float64(3,),
    /// bool bool(5,), u8 uint8(2, 2), i32 int32(2,), i64 int64(1, 3), i8 int8(2,), i16
    /// int16(2,), u16 uint16(2,), u32 uint32(1,), u64 uint64(1,), scalar float64(), empty
    /// float32(0, 3)` and the same for `tog_compressed.npz`; `zipfile.ZipFile(f).testzip()`
    /// returned `None` and `unzip -tq` found no errors.
    #[test]
    #[ignore = "writes files for a manual check with numpy"]
    fn write_files_for_the_numpy_check() {
        let dir = std::env::var_os("TOG_IO_CHECK_DIR")
            .map_or_else(std::env::temp_dir, std::path::PathBuf::from);
        std::fs::create_dir_all(&dir).expect("dir");
        let arrays = all_dtypes();
        write_all(&dir.join("tog_stored.npz"), &arrays, false);
        write_all(&dir.join("tog_compressed.npz"), &arrays, true);
    }

    #[test]
    fn missing_file_is_an_io_error() {
        let dir = tempfile::tempdir().expect("tempdir");
        let err = read_npz(&dir.path().join("nope.npz")).expect_err("missing");
        assert!(matches!(err, Error::Io { .. }), "{err}");
        assert!(err.to_string().contains("nope.npz"));
    }

    #[test]
    fn not_a_zip_is_a_format_error() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("junk.npz");
        std::fs::write(&path, b"definitely not a zip archive, but long enough").expect("write");
        assert_format_error(read_npz(&path), "junk.npz", "not a zip archive");
        std::fs::write(&path, b"").expect("write");
        assert_format_error(read_npz(&path), "junk.npz", "not a zip archive");
        // A bare .npy file is not an archive either.
        let npy = encode_npy(&NpyArray::f64(vec![2], vec![1.0, 2.0]).expect("a"));
        std::fs::write(&path, npy).expect("write");
        assert_format_error(read_npz(&path), "junk.npz", "not a zip archive");
    }

    #[test]
    fn every_truncation_is_a_format_error() {
        let dir = tempfile::tempdir().expect("tempdir");
        for name in ["numpy_savez.npz", "numpy_savez_compressed.npz"] {
            let bytes = std::fs::read(fixture(name)).expect("fixture");
            let path = dir.path().join("cut.npz");
            for len in 0..bytes.len() {
                std::fs::write(&path, &bytes[..len]).expect("write");
                assert_format_error(read_npz(&path), "cut.npz", "");
            }
        }
    }

    #[test]
    fn flipped_data_byte_is_a_crc_error() {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut bytes = std::fs::read(fixture("numpy_savez.npz")).expect("fixture");
        // The last byte of the first member's data (f32.npy, stored).
        let dir_entries = read_directory(&bytes).expect("directory");
        let first = &dir_entries[1];
        let end_of_first = first.local_offset as usize - 1;
        bytes[end_of_first] ^= 0x40;
        let path = dir.path().join("flipped.npz");
        std::fs::write(&path, &bytes).expect("write");
        assert_format_error(read_npz(&path), "flipped.npz", "CRC-32 mismatch");
    }

    #[test]
    fn any_flipped_byte_never_panics() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("flip.npz");
        for name in ["numpy_savez.npz", "numpy_savez_compressed.npz"] {
            let bytes = std::fs::read(fixture(name)).expect("fixture");
            for i in 0..bytes.len() {
                for bit in [0x01u8, 0x80] {
                    let mut b = bytes.clone();
                    b[i] ^= bit;
                    // Corruption in fields nobody checks (times, attributes) may pass.
                    match parse_archive(&b, &|_| true) {
                        Ok(_) => {}
                        Err(e) => assert!(!e.is_empty()),
                    }
                }
            }
            let mut b = bytes.clone();
            b[100] ^= 1;
            std::fs::write(&path, &b).expect("write");
            if let Err(e) = read_npz(&path) {
                assert!(matches!(e, Error::Format { .. }) && e.to_string().contains("flip.npz"));
            }
        }
    }

    #[test]
    fn corrupt_deflate_stream_is_a_format_error() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("deflate.npz");
        let a = NpyArray::f64(vec![64], (0..64).map(f64::from).collect()).expect("a");
        write_npz(&path, &[("a", &a)], true).expect("write");
        let mut bytes = std::fs::read(&path).expect("read");
        let e = &read_directory(&bytes).expect("dir")[0];
        let start = 30 + e.raw_name.len();
        // Block type 0b11 is reserved: an invalid deflate stream.
        bytes[start] |= 0b110;
        std::fs::write(&path, &bytes).expect("write");
        match read_npz(&path) {
            Err(e @ Error::Format { .. }) => {
                let msg = e.to_string();
                assert!(msg.contains("deflate.npz"), "{msg}");
                assert!(msg.contains("deflate") || msg.contains("CRC"), "{msg}");
            }
            other => panic!("expected a format error, got {other:?}"),
        }
    }

    #[test]
    fn named_arrays_are_read_without_inflating_the_others() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("two.npz");
        let a = NpyArray::f64(vec![4], vec![1.0, 2.0, 3.0, 4.0]).expect("a");
        let b = NpyArray::f64(vec![64], (0..64).map(f64::from).collect()).expect("b");
        write_npz(&path, &[("a", &a), ("b", &b)], true).expect("write");
        let mut bytes = std::fs::read(&path).expect("read");
        let entries = read_directory(&bytes).expect("dir");
        let e = &entries[1];
        assert_eq!(e.name, "b.npy");
        // an invalid deflate stream in `b` only (block type 0b11 is reserved)
        bytes[e.local_offset as usize + 30 + e.raw_name.len()] |= 0b110;
        std::fs::write(&path, &bytes).expect("write");
        let got = read_npz_arrays(&path, &["a"]).expect("`b` is never inflated");
        assert_eq!(got.keys().collect::<Vec<_>>(), ["a"]);
        assert_eq!(got["a"].to_f64(), [1.0, 2.0, 3.0, 4.0]);
        assert_format_error(
            read_npz_arrays(&path, &["a", "b"]),
            "two.npz",
            "member `b.npy`",
        );
        assert_format_error(read_npz(&path), "two.npz", "member `b.npy`");
        assert_format_error(
            read_npz_arrays(&path, &["a", "c"]),
            "two.npz",
            "no array `c`; it holds: a, b",
        );
    }

    #[test]
    fn missing_member_is_a_format_error() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = fixture("numpy_savez.npz");
        let a = read_npz_array(&path, "f64").expect("present");
        assert_eq!(a.to_f64(), [0.5, -1.25, 1e300]);
        assert_format_error(
            read_npz_array(&path, "poses"),
            "numpy_savez.npz",
            "no array `poses`; it holds: f32, f64, fortran, i32, i64, mask, scalar, u16, u8",
        );
        // A directory entry whose member is not where it says.
        let mut bytes = std::fs::read(&path).expect("read");
        let entries = read_directory(&bytes).expect("dir");
        let dir_start = find_directory(&bytes).expect("eocd").offset;
        assert_eq!(entries[0].local_offset, 0);
        // Point the first entry's local header offset past the end of the file.
        bytes[dir_start + 42..dir_start + 46].copy_from_slice(&0x7fff_0000u32.to_le_bytes());
        let bad = dir.path().join("dangling.npz");
        std::fs::write(&bad, &bytes).expect("write");
        assert_format_error(read_npz(&bad), "dangling.npz", "no local file header");
    }

    #[test]
    fn unsupported_method_is_named() {
        let npy = encode_npy(&NpyArray::u8(vec![1], vec![7]).expect("a"));
        let mut zip = craft_zip(&[("a.npy", &npy)], ZipStyle::default());
        // Patch the method in the local header and the central directory to 12 (bzip2).
        let d = find_directory(&zip).expect("dir").offset;
        zip[8..10].copy_from_slice(&12u16.to_le_bytes());
        zip[d + 10..d + 12].copy_from_slice(&12u16.to_le_bytes());
        let err = parse_archive(&zip, &|_| true).expect_err("bzip2");
        assert!(err.contains("compression method 12 (bzip2)"), "{err}");
    }

    /// Variants of zip structure for [`craft_zip`].
    #[derive(Clone, Copy, Default)]
    struct ZipStyle {
        data_descriptor: bool,
        zip64_local: bool,
        zip64_central: bool,
        zip64_eocd: bool,
    }

    /// A stored zip archive built by hand, with the structures other writers use.
    fn craft_zip(members: &[(&str, &[u8])], s: ZipStyle) -> Vec<u8> {
        let mut out = Vec::new();
        let mut central = Vec::new();
        for (name, data) in members {
            let offset = out.len() as u64;
            let crc = crc32fast::hash(data);
            let size = data.len() as u64;
            let flags: u16 = if s.data_descriptor { 8 } else { 0 };
            out.extend_from_slice(&LOCAL_SIG.to_le_bytes());
            out.extend_from_slice(&45u16.to_le_bytes());
            out.extend_from_slice(&flags.to_le_bytes());
            out.extend_from_slice(&0u16.to_le_bytes()); // stored
            out.extend_from_slice(&[0, 0, 0x21, 0]);
            let local_extra: Vec<u8> = if s.zip64_local {
                let mut e = vec![1, 0, 16, 0];
                e.extend_from_slice(&size.to_le_bytes());
                e.extend_from_slice(&size.to_le_bytes());
                e
            } else {
                Vec::new()
            };
            if s.data_descriptor {
                out.extend_from_slice(&[0; 4]);
            } else {
                out.extend_from_slice(&crc.to_le_bytes());
            }
            let size32 = if s.zip64_local {
                u32::MAX
            } else if s.data_descriptor {
                0
            } else {
                size as u32
            };
            out.extend_from_slice(&size32.to_le_bytes());
            out.extend_from_slice(&size32.to_le_bytes());
            out.extend_from_slice(&(name.len() as u16).to_le_bytes());
            out.extend_from_slice(&(local_extra.len() as u16).to_le_bytes());
            out.extend_from_slice(name.as_bytes());
            out.extend_from_slice(&local_extra);
            out.extend_from_slice(data);
            if s.data_descriptor {
                out.extend_from_slice(&0x0807_4b50u32.to_le_bytes());
                out.extend_from_slice(&crc.to_le_bytes());
                if s.zip64_local {
                    out.extend_from_slice(&size.to_le_bytes());
                    out.extend_from_slice(&size.to_le_bytes());
                } else {
                    out.extend_from_slice(&(size as u32).to_le_bytes());
                    out.extend_from_slice(&(size as u32).to_le_bytes());
                }
            }
            let central_extra: Vec<u8> = if s.zip64_central {
                let mut e = vec![1, 0, 24, 0];
                e.extend_from_slice(&size.to_le_bytes());
                e.extend_from_slice(&size.to_le_bytes());
                e.extend_from_slice(&offset.to_le_bytes());
                e
            } else {
                Vec::new()
            };
            let (s32, o32) = if s.zip64_central {
                (u32::MAX, u32::MAX)
            } else {
                (size as u32, offset as u32)
            };
            central.extend_from_slice(&CENTRAL_SIG.to_le_bytes());
            central.extend_from_slice(&VERSION_MADE_BY.to_le_bytes());
            central.extend_from_slice(&45u16.to_le_bytes());
            central.extend_from_slice(&flags.to_le_bytes());
            central.extend_from_slice(&0u16.to_le_bytes());
            central.extend_from_slice(&[0, 0, 0x21, 0]);
            central.extend_from_slice(&crc.to_le_bytes());
            central.extend_from_slice(&s32.to_le_bytes());
            central.extend_from_slice(&s32.to_le_bytes());
            central.extend_from_slice(&(name.len() as u16).to_le_bytes());
            central.extend_from_slice(&(central_extra.len() as u16).to_le_bytes());
            central.extend_from_slice(&[0; 6]); // comment, disk, internal attributes
            central.extend_from_slice(&EXTERNAL_ATTR.to_le_bytes());
            central.extend_from_slice(&o32.to_le_bytes());
            central.extend_from_slice(name.as_bytes());
            central.extend_from_slice(&central_extra);
        }
        let cd_offset = out.len() as u64;
        let cd_size = central.len() as u64;
        let n = members.len() as u64;
        out.extend_from_slice(&central);
        if s.zip64_eocd {
            let record = out.len() as u64;
            out.extend_from_slice(&ZIP64_EOCD_SIG.to_le_bytes());
            out.extend_from_slice(&44u64.to_le_bytes());
            out.extend_from_slice(&45u16.to_le_bytes());
            out.extend_from_slice(&45u16.to_le_bytes());
            out.extend_from_slice(&[0; 8]);
            out.extend_from_slice(&n.to_le_bytes());
            out.extend_from_slice(&n.to_le_bytes());
            out.extend_from_slice(&cd_size.to_le_bytes());
            out.extend_from_slice(&cd_offset.to_le_bytes());
            out.extend_from_slice(&ZIP64_LOCATOR_SIG.to_le_bytes());
            out.extend_from_slice(&0u32.to_le_bytes());
            out.extend_from_slice(&record.to_le_bytes());
            out.extend_from_slice(&1u32.to_le_bytes());
        }
        out.extend_from_slice(&EOCD_SIG.to_le_bytes());
        out.extend_from_slice(&[0; 4]);
        if s.zip64_eocd {
            out.extend_from_slice(&[0xff; 4]);
            out.extend_from_slice(&[0xff; 8]);
        } else {
            out.extend_from_slice(&(n as u16).to_le_bytes());
            out.extend_from_slice(&(n as u16).to_le_bytes());
            out.extend_from_slice(&(cd_size as u32).to_le_bytes());
            out.extend_from_slice(&(cd_offset as u32).to_le_bytes());
        }
        out.extend_from_slice(&0u16.to_le_bytes());
        out
    }

    #[test]
    fn reads_data_descriptors_and_zip64_structures() {
        let a = NpyArray::f32(vec![2, 2], vec![1.0, 2.0, 3.0, 4.0]).expect("a");
        let b = NpyArray::bool(vec![3], vec![true, false, true]).expect("b");
        let (na, nb) = (encode_npy(&a), encode_npy(&b));
        let members: [(&str, &[u8]); 3] = [("a.npy", &na), ("notes.txt", b"hello"), ("b.npy", &nb)];
        for bits in 0..16u8 {
            let style = ZipStyle {
                data_descriptor: bits & 1 != 0,
                zip64_local: bits & 2 != 0,
                zip64_central: bits & 4 != 0,
                zip64_eocd: bits & 8 != 0,
            };
            let zip = craft_zip(&members, style);
            let got =
                parse_archive(&zip, &|_| true).unwrap_or_else(|e| panic!("style {bits:#b}: {e}"));
            assert_eq!(
                got.len(),
                2,
                "style {bits:#b}: non-.npy members are skipped"
            );
            assert_eq!(got["a"], a);
            assert_eq!(got["b"], b);
        }
        // A zip64 locator that points nowhere.
        let mut zip = craft_zip(
            &members,
            ZipStyle {
                zip64_eocd: true,
                ..ZipStyle::default()
            },
        );
        let loc = zip.len() - EOCD_LEN - 20;
        zip[loc + 8..loc + 16].copy_from_slice(&u64::MAX.to_le_bytes());
        let err = parse_archive(&zip, &|_| true).expect_err("bad locator");
        assert!(err.contains("ZIP64"), "{err}");
        // Central 0xFFFFFFFF fields without the extra field.
        let style = ZipStyle {
            zip64_central: true,
            ..ZipStyle::default()
        };
        let mut zip = craft_zip(&members[..1], style);
        let d = find_directory(&zip).expect("dir").offset;
        zip[d + 30..d + 32].copy_from_slice(&0u16.to_le_bytes()); // extra length 0
        let err = parse_archive(&zip, &|_| true).expect_err("missing zip64 extra");
        assert!(err.contains("ZIP64"), "{err}");
    }

    /// A `.npy` file with a hand-written header (padded like numpy, or not).
    fn npy_with_header(major: u8, header: &str, data: &[u8]) -> Vec<u8> {
        let mut out = NPY_MAGIC.to_vec();
        out.extend_from_slice(&[major, 0]);
        let text = format!("{header}\n");
        if major == 1 {
            out.extend_from_slice(&(text.len() as u16).to_le_bytes());
        } else {
            out.extend_from_slice(&(text.len() as u32).to_le_bytes());
        }
        out.extend_from_slice(text.as_bytes());
        out.extend_from_slice(data);
        out
    }

    #[test]
    fn npy_header_variants() {
        let le: Vec<u8> = [1.0f64, 2.0, 3.0, 4.0, 5.0, 6.0]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        let be: Vec<u8> = [1.0f64, 2.0, 3.0, 4.0, 5.0, 6.0]
            .iter()
            .flat_map(|v| v.to_be_bytes())
            .collect();
        let c = NpyArray::f64(vec![2, 3], vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).expect("c");
        let header = "{'descr': '<f8', 'fortran_order': False, 'shape': (2, 3), }";
        for major in [1, 2, 3] {
            assert_eq!(
                parse_npy(&npy_with_header(major, header, &le)).expect("v"),
                c
            );
        }
        // Python 2 longs, double quotes, other key order, big-endian.
        let py2 = "{\"shape\": (2L, 3L), 'fortran_order': False, 'descr': '>f8'}";
        assert_eq!(parse_npy(&npy_with_header(1, py2, &be)).expect("py2"), c);
        // Fortran order, 3-D: element [i, j, k] is stored at i + 2 j + 6 k.
        let f: Vec<u8> = (0..24u8).collect();
        let fortran = "{'descr': '|u1', 'fortran_order': True, 'shape': (2, 3, 4), }";
        let got = parse_npy(&npy_with_header(1, fortran, &f)).expect("fortran");
        let NpyData::U8(values) = &got.data else {
            panic!("u8")
        };
        for i in 0..2 {
            for j in 0..3 {
                for k in 0..4 {
                    assert_eq!(values[i * 12 + j * 4 + k] as usize, i + 2 * j + 6 * k);
                }
            }
        }
        assert_eq!(c_to_fortran(values, &[2, 3, 4]), f);
        // Rejections, each with a reason.
        let cases = [
            (
                "{'descr': '<c16', 'fortran_order': False, 'shape': (1,), }",
                "unsupported dtype '<c16'",
            ),
            (
                "{'descr': '|O', 'fortran_order': False, 'shape': (1,), }",
                "pickled",
            ),
            (
                "{'descr': [('a', '<f8')], 'fortran_order': False, 'shape': (1,), }",
                "structured",
            ),
            ("{'descr': '<f8', 'shape': (1,), }", "lacks"),
            (
                "{'descr': '<f8', 'fortran_order': False, 'shape': (1,), 'x': 1}",
                "unexpected entry",
            ),
            (
                "{'descr': '<f8', 'fortran_order': False, 'shape': (-1,), }",
                "cannot parse",
            ),
            (
                "{'descr': '<f8', 'fortran_order': False, 'shape': (99999999999, 99999999999), }",
                "impossibly large",
            ),
            (
                "{'descr': '<f8', 'fortran_order': False, 'shape': (7,), }",
                "truncated",
            ),
            (
                "{'descr': '<f8', 'fortran_order': False, 'shape': (5,), }",
                "unexpected bytes",
            ),
            (
                "{'descr': '<f8', 'fortran_order': False, 'shape': (6,)",
                "cannot parse",
            ),
            ("[1, 2]", "not a dict"),
            (
                "{'descr': '|f8', 'fortran_order': False, 'shape': (6,), }",
                "only valid for one-byte",
            ),
        ];
        for (header, needle) in cases {
            let err = parse_npy(&npy_with_header(1, header, &le)).expect_err(header);
            assert!(err.contains(needle), "{header}: {err}");
        }
        let mut v4 = npy_with_header(1, header, &le);
        v4[6] = 4;
        assert!(parse_npy(&v4).expect_err("v4").contains("version 4.0"));
        assert!(
            parse_npy(b"\x93NUMPY\x01\x00\xff\xff{")
                .expect_err("short")
                .contains("header claims")
        );
    }

    #[test]
    fn conversions_and_constructors() {
        let b = NpyArray::bool(vec![3], vec![true, false, true]).expect("b");
        assert_eq!(b.to_f64(), [1.0, 0.0, 1.0]);
        assert_eq!(b.to_f32(), [1.0, 0.0, 1.0]);
        assert_eq!(b.descr(), "|b1");
        let f = NpyArray::f32(vec![2, 2], vec![0.0, -0.5, f32::NAN, 2.0]).expect("f");
        assert_eq!(f.to_bool(), [false, true, true, true]);
        assert_eq!(f.len(), 4);
        assert!(!f.is_empty());
        let u = NpyArray::u8(vec![2], vec![0, 200]).expect("u");
        assert_eq!(u.to_f64(), [0.0, 200.0]);
        assert!(NpyArray::i64(vec![0], vec![]).expect("empty").is_empty());
        assert!(
            NpyArray::i32(vec![], vec![5]).is_ok(),
            "0-d arrays hold one element"
        );
        let err = NpyArray::f64(vec![2, 3], vec![1.0; 5]).expect_err("mismatch");
        assert!(matches!(err, Error::InvalidArgument { .. }), "{err}");
        assert!(err.to_string().contains("(2, 3)"), "{err}");
        assert!(NpyArray::f64(vec![usize::MAX, 2], vec![]).is_err());
        assert_eq!(shape_repr(&[5]), "(5,)");
        assert_eq!(shape_repr(&[]), "()");
        assert_eq!(shape_repr(&[3, 4]), "(3, 4)");
    }

    #[test]
    fn writer_rejects_bad_input() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("bad.npz");
        let a = NpyArray::f64(vec![1], vec![1.0]).expect("a");
        let err = write_npz(&path, &[("a", &a), ("a", &a)], false).expect_err("duplicate");
        assert!(matches!(err, Error::InvalidArgument { .. }), "{err}");
        let broken = NpyArray {
            shape: vec![4],
            data: NpyData::F64(vec![1.0]),
        };
        let err = write_npz(&path, &[("broken", &broken)], false).expect_err("shape");
        assert!(err.to_string().contains("broken"), "{err}");
        assert!(!path.exists(), "nothing is written for rejected input");
        let missing_dir = dir.path().join("no/such/dir.npz");
        let err = write_npz(&missing_dir, &[("a", &a)], false).expect_err("io");
        assert!(matches!(err, Error::Io { .. }), "{err}");
    }
}
