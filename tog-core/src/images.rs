//! Plain image buffers: RGB, depth (metres), binary masks and instance labels.
//!
//! Row-major, `index = v * width + u`. These types own their pixels and validate their
//! size on construction, so a mismatched buffer is an `Err` at the boundary instead of a
//! panic deep inside a detector.

use crate::error::{Error, Result};

fn check_len(
    what: &'static str,
    width: u32,
    height: u32,
    channels: usize,
    got: usize,
) -> Result<()> {
    let expected = width as usize * height as usize * channels;
    if width == 0 || height == 0 || got != expected {
        return Err(Error::BufferLength {
            what,
            width,
            height,
            expected,
            got,
        });
    }
    Ok(())
}

/// An 8-bit RGB image.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RgbImage {
    width: u32,
    height: u32,
    data: Vec<u8>,
}

impl RgbImage {
    /// Wraps interleaved RGB bytes (`3 * width * height` of them).
    pub fn new(width: u32, height: u32, data: Vec<u8>) -> Result<Self> {
        check_len("rgb", width, height, 3, data.len())?;
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// An image filled with one colour.
    pub fn filled(width: u32, height: u32, rgb: [u8; 3]) -> Result<Self> {
        let data = rgb
            .iter()
            .copied()
            .cycle()
            .take(3 * width as usize * height as usize)
            .collect();
        Self::new(width, height, data)
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }
    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }
    /// `(width, height)`.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }
    /// Interleaved RGB bytes.
    pub fn as_bytes(&self) -> &[u8] {
        &self.data
    }
    /// Consumes the image into its bytes.
    pub fn into_bytes(self) -> Vec<u8> {
        self.data
    }

    /// Colour at `(u, v)`; `None` outside the image.
    pub fn get(&self, u: u32, v: u32) -> Option<[u8; 3]> {
        if u >= self.width || v >= self.height {
            return None;
        }
        let i = 3 * (v as usize * self.width as usize + u as usize);
        Some([self.data[i], self.data[i + 1], self.data[i + 2]])
    }

    /// The sub-image `[u0, u0 + width) × [v0, v0 + height)`, clipped to the image.
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] when nothing of it is inside the image (a corner
    /// right of or below the image, or a zero size).
    pub fn crop(&self, u0: u32, v0: u32, width: u32, height: u32) -> Result<Self> {
        let u1 = (u0.saturating_add(width)).min(self.width);
        let v1 = (v0.saturating_add(height)).min(self.height);
        let (w, h) = (u1.saturating_sub(u0), v1.saturating_sub(v0));
        if w == 0 || h == 0 {
            return Err(Error::invalid_argument(
                "crop",
                format!(
                    "the {width} x {height} window at ({u0}, {v0}) holds no pixel of the \
                     {} x {} image; start it inside the image with a nonzero size",
                    self.width, self.height
                ),
            ));
        }
        let mut data = Vec::with_capacity(3 * w as usize * h as usize);
        for v in v0..v1 {
            let row = 3 * (v as usize * self.width as usize + u0 as usize);
            data.extend_from_slice(&self.data[row..row + 3 * w as usize]);
        }
        Self::new(w, h, data)
    }

    /// The largest image [`RgbImage::upscaled`] makes, in pixels (a 16k × 16k image:
    /// 768 MiB).
    pub const MAX_UPSCALED_PIXELS: u64 = 1 << 28;

    /// The image enlarged `factor` times with nearest-neighbour sampling (pixel `(u, v)`
    /// becomes the block starting at `(factor·u, factor·v)`; a factor of 0 counts as 1).
    ///
    /// # Errors
    /// [`Error::InvalidArgument`] when the result would exceed
    /// [`RgbImage::MAX_UPSCALED_PIXELS`].
    pub fn upscaled(&self, factor: u32) -> Result<Self> {
        let f = factor.max(1);
        let pixels = u64::from(self.width) * u64::from(self.height) * u64::from(f) * u64::from(f);
        if pixels > Self::MAX_UPSCALED_PIXELS {
            return Err(Error::invalid_argument(
                "factor",
                format!(
                    "{f} times the {} x {} image is {pixels} pixels, more than the {} allowed; \
                     upscale a crop or use a smaller factor",
                    self.width,
                    self.height,
                    Self::MAX_UPSCALED_PIXELS
                ),
            ));
        }
        let (w, h) = (self.width * f, self.height * f);
        let mut data = Vec::with_capacity(3 * w as usize * h as usize);
        for v in 0..h {
            for u in 0..w {
                let i = 3 * ((v / f) as usize * self.width as usize + (u / f) as usize);
                data.extend_from_slice(&self.data[i..i + 3]);
            }
        }
        Ok(Self {
            width: w,
            height: h,
            data,
        })
    }

    /// Sets the colour at `(u, v)`; ignored outside the image (drawing clips).
    pub fn put(&mut self, u: i64, v: i64, rgb: [u8; 3]) {
        if u < 0 || v < 0 || u >= i64::from(self.width) || v >= i64::from(self.height) {
            return;
        }
        let i = 3 * (v as usize * self.width as usize + u as usize);
        self.data[i..i + 3].copy_from_slice(&rgb);
    }
}

/// A depth image in metres along the optical axis. `0.0` means "no reading".
///
/// Every stored value is finite and ≥ 0: NaN, infinite and negative readings are either
/// rejected ([`DepthImage::new`]) or marked missing ([`DepthImage::from_metres_lossy`]).
#[derive(Clone, Debug, PartialEq)]
pub struct DepthImage {
    width: u32,
    height: u32,
    data: Vec<f32>,
}

impl DepthImage {
    /// Wraps depth in metres, rejecting NaN, infinite or negative values with the pixel
    /// that held them.
    pub fn new(width: u32, height: u32, data: Vec<f32>) -> Result<Self> {
        check_len("depth", width, height, 1, data.len())?;
        if let Some(i) = data.iter().position(|d| !(d.is_finite() && *d >= 0.0)) {
            return Err(Error::InvalidDepth {
                u: (i % width as usize) as u32,
                v: (i / width as usize) as u32,
                value: data[i],
            });
        }
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// Wraps depth in metres, marking NaN, infinite and negative values as missing (0).
    /// This is what a driver that reports holes as NaN wants.
    pub fn from_metres_lossy(width: u32, height: u32, mut data: Vec<f32>) -> Result<Self> {
        check_len("depth", width, height, 1, data.len())?;
        for d in &mut data {
            if !(d.is_finite() && *d >= 0.0) {
                *d = 0.0;
            }
        }
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// From integer depth units (e.g. uint16 millimetres with `metres_per_unit = 0.001`).
    /// Zero stays "no reading".
    pub fn from_units(
        width: u32,
        height: u32,
        units: &[u16],
        metres_per_unit: f64,
    ) -> Result<Self> {
        // every unit count must land on a finite f32 depth
        if !(metres_per_unit.is_finite()
            && metres_per_unit > 0.0
            && f64::from(u16::MAX) * metres_per_unit <= f64::from(f32::MAX))
        {
            return Err(Error::invalid_argument(
                "metres_per_unit",
                format!(
                    "must be > 0 and small enough that 65535 units are a finite depth \
                     (≤ 5e33), got {metres_per_unit}"
                ),
            ));
        }
        check_len("depth", width, height, 1, units.len())?;
        let data = units
            .iter()
            .map(|&d| (f64::from(d) * metres_per_unit) as f32)
            .collect();
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// To integer depth units, rounded; values that do not fit in `u16` become 0 (no reading).
    pub fn to_units(&self, metres_per_unit: f64) -> Vec<u16> {
        self.data
            .iter()
            .map(|&d| {
                let x = (f64::from(d) / metres_per_unit).round();
                if x > 0.0 && x <= f64::from(u16::MAX) {
                    x as u16
                } else {
                    0
                }
            })
            .collect()
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }
    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }
    /// `(width, height)`.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }
    /// Raw values in metres, 0 for missing.
    pub fn as_slice(&self) -> &[f32] {
        &self.data
    }

    /// Depth at `(u, v)` in metres; `None` outside the image or where there is no reading.
    pub fn get(&self, u: u32, v: u32) -> Option<f32> {
        if u >= self.width || v >= self.height {
            return None;
        }
        let d = self.data[v as usize * self.width as usize + u as usize];
        (d > 0.0).then_some(d)
    }

    /// Number of pixels with a reading.
    pub fn valid_count(&self) -> usize {
        self.data.iter().filter(|d| **d > 0.0).count()
    }

    /// The valid pixel nearest to `(u, v)` within a square window of `radius` pixels
    /// (ties broken by scan order), or `None`.
    pub fn nearest_valid(&self, u: u32, v: u32, radius: u32) -> Option<(u32, u32)> {
        let mut best: Option<((u32, u32), u128)> = None;
        let (u0, v0) = (u.saturating_sub(radius), v.saturating_sub(radius));
        let u1 = u.saturating_add(radius).min(self.width.saturating_sub(1));
        let v1 = v.saturating_add(radius).min(self.height.saturating_sub(1));
        for vv in v0..=v1 {
            for uu in u0..=u1 {
                if self.get(uu, vv).is_some() {
                    // u128: a click far outside the image is up to 2^32 px away
                    let du = u128::from(uu.abs_diff(u));
                    let dv = u128::from(vv.abs_diff(v));
                    let d2 = du * du + dv * dv;
                    if best.is_none_or(|(_, b)| d2 < b) {
                        best = Some(((uu, vv), d2));
                    }
                }
            }
        }
        best.map(|(p, _)| p)
    }
}

/// A binary mask (true = selected).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Mask {
    width: u32,
    height: u32,
    data: Vec<bool>,
}

impl Mask {
    /// Wraps one boolean per pixel.
    pub fn new(width: u32, height: u32, data: Vec<bool>) -> Result<Self> {
        check_len("mask", width, height, 1, data.len())?;
        Ok(Self {
            width,
            height,
            data,
        })
    }

    /// An all-false mask.
    pub fn empty(width: u32, height: u32) -> Self {
        Self {
            width,
            height,
            data: vec![false; width as usize * height as usize],
        }
    }

    /// A mask from a predicate on `(u, v)`.
    pub fn from_fn(width: u32, height: u32, mut f: impl FnMut(u32, u32) -> bool) -> Self {
        let mut data = Vec::with_capacity(width as usize * height as usize);
        for v in 0..height {
            for u in 0..width {
                data.push(f(u, v));
            }
        }
        Self {
            width,
            height,
            data,
        }
    }

    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }
    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }
    /// `(width, height)`.
    pub fn size(&self) -> (u32, u32) {
        (self.width, self.height)
    }
    /// One boolean per pixel, row-major.
    pub fn as_slice(&self) -> &[bool] {
        &self.data
    }

    /// Whether `(u, v)` is selected (false outside the image).
    pub fn get(&self, u: u32, v: u32) -> bool {
        u < self.width
            && v < self.height
            && self.data[v as usize * self.width as usize + u as usize]
    }

    /// Selects or clears `(u, v)`; ignored outside the image.
    pub fn set(&mut self, u: u32, v: u32, on: bool) {
        if u < self.width && v < self.height {
            self.data[v as usize * self.width as usize + u as usize] = on;
        }
    }

    /// Number of selected pixels.
    pub fn count(&self) -> usize {
        self.data.iter().filter(|b| **b).count()
    }

    /// True when no pixel is selected.
    pub fn is_empty(&self) -> bool {
        !self.data.iter().any(|b| *b)
    }

    /// Selected pixels in scan order.
    pub fn pixels(&self) -> impl Iterator<Item = (u32, u32)> + '_ {
        let w = self.width as usize;
        self.data
            .iter()
            .enumerate()
            .filter(|(_, b)| **b)
            .map(move |(i, _)| ((i % w) as u32, (i / w) as u32))
    }

    /// Mean pixel of the selection, or `None` when empty.
    pub fn centroid(&self) -> Option<(f64, f64)> {
        let (mut su, mut sv, mut n) = (0.0, 0.0, 0usize);
        for (u, v) in self.pixels() {
            su += f64::from(u);
            sv += f64::from(v);
            n += 1;
        }
        (n > 0).then(|| (su / n as f64, sv / n as f64))
    }

    /// Pixels that are selected and have a selected-to-unselected 4-neighbour (or touch the
    /// image border).
    pub fn boundary(&self) -> Mask {
        Mask::from_fn(self.width, self.height, |u, v| {
            self.get(u, v)
                && (u == 0
                    || v == 0
                    || u + 1 == self.width
                    || v + 1 == self.height
                    || !self.get(u - 1, v)
                    || !self.get(u + 1, v)
                    || !self.get(u, v - 1)
                    || !self.get(u, v + 1))
        })
    }
}

/// An instance label image: `0` for background, `id + 1` for object `id`
/// (GraspNet-1Billion's `label/%04d.png` convention).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct LabelImage {
    width: u32,
    height: u32,
    data: Vec<u16>,
}

impl LabelImage {
    /// Wraps one label per pixel.
    pub fn new(width: u32, height: u32, data: Vec<u16>) -> Result<Self> {
        check_len("label", width, height, 1, data.len())?;
        Ok(Self {
            width,
            height,
            data,
        })
    }
    /// Width in pixels.
    pub fn width(&self) -> u32 {
        self.width
    }
    /// Height in pixels.
    pub fn height(&self) -> u32 {
        self.height
    }
    /// Labels, row-major.
    pub fn as_slice(&self) -> &[u16] {
        &self.data
    }
    /// Label at `(u, v)`, `None` outside.
    pub fn get(&self, u: u32, v: u32) -> Option<u16> {
        (u < self.width && v < self.height)
            .then(|| self.data[v as usize * self.width as usize + u as usize])
    }
    /// Mask of the pixels that show object `id` (label `id + 1`; `u16::MAX`, which has
    /// no label, shows nowhere).
    pub fn mask_of(&self, id: u16) -> Mask {
        let label = id.checked_add(1);
        Mask {
            width: self.width,
            height: self.height,
            data: self.data.iter().map(|&l| Some(l) == label).collect(),
        }
    }
    /// Number of pixels showing object `id` (0 for `u16::MAX`, which has no label).
    pub fn count_of(&self, id: u16) -> usize {
        let Some(label) = id.checked_add(1) else {
            return 0;
        };
        self.data.iter().filter(|&&l| l == label).count()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffers_of_the_wrong_length_are_rejected() {
        assert!(matches!(
            RgbImage::new(4, 4, vec![0; 47]),
            Err(Error::BufferLength {
                expected: 48,
                got: 47,
                ..
            })
        ));
        assert!(DepthImage::new(4, 4, vec![0.5; 15]).is_err());
        assert!(Mask::new(0, 4, vec![]).is_err());
    }

    #[test]
    fn nan_depth_is_an_error_naming_the_pixel() {
        let mut d = vec![0.5f32; 16];
        d[6] = f32::NAN;
        match DepthImage::new(4, 4, d.clone()) {
            Err(Error::InvalidDepth { u: 2, v: 1, value }) => assert!(value.is_nan()),
            other => panic!("expected InvalidDepth at (2, 1), got {other:?}"),
        }
        d[7] = -1.0;
        d[8] = f32::INFINITY;
        let lossy = DepthImage::from_metres_lossy(4, 4, d).expect("lossy accepts");
        assert_eq!(lossy.get(2, 1), None);
        assert_eq!(lossy.get(3, 1), None);
        assert_eq!(lossy.get(0, 2), None);
        assert_eq!(lossy.valid_count(), 13);
    }

    #[test]
    fn units_round_trip() {
        let mm: Vec<u16> = (0..16).map(|i| i * 100).collect();
        let d = DepthImage::from_units(4, 4, &mm, 0.001).expect("valid");
        assert_eq!(d.get(0, 0), None);
        assert!((d.get(1, 0).expect("valid") - 0.1).abs() < 1e-6);
        assert_eq!(d.to_units(0.001), mm);
    }

    #[test]
    fn nearest_valid_searches_a_window() {
        let mut data = vec![0.0f32; 100];
        data[5 * 10 + 7] = 1.0;
        let d = DepthImage::new(10, 10, data).expect("valid");
        assert_eq!(d.nearest_valid(5, 5, 2), Some((7, 5)));
        assert_eq!(d.nearest_valid(5, 5, 1), None);
        assert_eq!(d.nearest_valid(9, 9, 3), None);
    }

    #[test]
    fn crop_and_upscale() {
        let img = RgbImage::new(4, 3, (0..36).map(|x| x as u8).collect()).expect("valid");
        let c = img.crop(1, 1, 2, 5).expect("clipped to the image");
        assert_eq!(c.size(), (2, 2));
        assert_eq!(c.get(0, 0), img.get(1, 1));
        assert_eq!(c.get(1, 1), img.get(2, 2));
        let up = c.upscaled(3).expect("small enough");
        assert_eq!(up.size(), (6, 6));
        assert_eq!(up.get(5, 2), c.get(1, 0));
        assert!(img.crop(9, 9, 2, 2).is_err());
        // a corner right of the image whose rows reach its last row
        let big = RgbImage::filled(10, 10, [1, 2, 3]).expect("valid");
        let err = big.crop(11, 5, 2, 10).expect_err("nothing inside");
        assert!(err.to_string().contains("(11, 5)"), "{err}");
        assert!(big.crop(3, 3, 0, 4).is_err(), "zero width");
        let err = big.upscaled(1 << 14).expect_err("2^34 pixels");
        assert!(err.to_string().contains("factor"), "{err}");
        assert_eq!(big.upscaled(0).expect("as 1"), big);
    }

    #[test]
    fn extreme_arguments_are_errors_or_clipped_not_overflows() {
        let mut data = vec![0.0f32; 100];
        data[5 * 10 + 7] = 1.0;
        let d = DepthImage::new(10, 10, data).expect("valid");
        assert_eq!(
            d.nearest_valid(5, 5, u32::MAX),
            Some((7, 5)),
            "search anywhere"
        );
        assert_eq!(d.nearest_valid(u32::MAX, 5, u32::MAX), Some((7, 5)));
        let l = LabelImage::new(2, 1, vec![0, u16::MAX]).expect("valid");
        assert!(l.mask_of(u16::MAX).is_empty(), "u16::MAX has no label");
        assert_eq!(l.count_of(u16::MAX), 0);
        assert_eq!(l.count_of(u16::MAX - 1), 1);
        let err = DepthImage::from_units(1, 1, &[u16::MAX], 1e35).expect_err("inf depth");
        assert!(err.to_string().contains("metres_per_unit"), "{err}");
    }

    #[test]
    fn mask_helpers() {
        let m = Mask::from_fn(5, 5, |u, v| (1..4).contains(&u) && (1..4).contains(&v));
        assert_eq!(m.count(), 9);
        assert_eq!(m.centroid(), Some((2.0, 2.0)));
        assert_eq!(m.boundary().count(), 8);
        assert!(Mask::empty(3, 3).is_empty());
        let l = LabelImage::new(2, 1, vec![0, 3]).expect("valid");
        assert_eq!(l.mask_of(2).count(), 1);
        assert_eq!(l.count_of(0), 0);
    }
}
