//! Colour science for language grounding: sRGB → CIELAB, CIEDE2000, and naming a set of
//! pixels with the basic colour terms in a way that survives shading.
//!
//! # Naming under shading
//!
//! tog-sim's renderer multiplies each albedo by a Lambertian factor `k` (ambient 0.35 up
//! to about 1.1 with noise), and a real camera's exposure does much the same. Scaling a
//! colour keeps its hue and its chroma *relative to its lightness*, but moves L\* and C\*
//! a long way: orange at `k = 0.4` has L\* ≈ 25. So a name is not one point in Lab but
//! the curve of its prototype under every admissible shading, `{ k · prototype : k ∈
//! [K_MIN, K_MAX] }` (scaled in sRGB and clipped at 255, as the renderer does), and the
//! distance of an observation to a name is the smallest CIEDE2000 distance to that
//! curve ([`ColourEstimate::distance`]). Minimising over `k` removes brightness, which
//! leaves hue and saturation to tell chromatic names apart; L\* still matters where the
//! curves differ in it:
//!
//! - **black, grey, white** differ only in L\*, and a 3× shading range covers most of the
//!   achromatic scale. The prototypes are placed so that the curves barely overlap:
//!   white (the palette's 225) spans sRGB 79–248 (L\* 33–97), grey (60) spans 21–66
//!   (L\* 7–28) and black (20) spans 7–22 (L\* 2–8). A shaded white object is therefore
//!   still "white", at the price that a fully lit mid-grey card (sRGB 128) is named white
//!   too: from one patch of pixels, unknown shading and albedo cannot be told apart, and
//!   the white object is the one our scenes contain (the anchoring rule of lightness
//!   perception, "the brightest surface is white", makes the same call).
//! - **brown vs orange/yellow**: brown is a dark, desaturated orange-yellow. Under
//!   shading a dark *saturated* orange stays orange (it is an orange object in shadow);
//!   brown needs the lower chroma-to-lightness ratio of wood and cardboard, which the
//!   prototype (sRGB [155, 115, 75], between tog-sim's pale wooden table and a classic
//!   brown) carries through every `k`. A saturated dark brown such as "saddle brown"
//!   [140, 80, 40] is therefore named orange: it *is* an orange albedo at `k ≈ 0.6`.
//!
//! # Prototypes
//!
//! The nine names tog-sim paints with use its albedos, so a rendered object matches its
//! name exactly up to noise: red [200, 35, 35], green [40, 160, 60], blue [40, 70, 205],
//! yellow [225, 200, 40], orange [235, 120, 25], purple [125, 55, 170], cyan
//! [40, 180, 195], white [225, 225, 225], pink [235, 120, 170]. They are also close to
//! the focal colours of those terms. Brown [155, 115, 75], grey [60, 60, 60] and black
//! [20, 20, 20] are chosen as explained above.
//!
//! # Likelihoods
//!
//! [`ColourEstimate::likelihood`] is `exp(−d² / 2σ²)` with `d` the shade-compensated
//! distance and σ = [`SIGMA_DE`] ΔE00: 1 for a perfect match up to shading, about 0.3 for
//! the nearest other palette colour under the darkest shading (blue vs purple at
//! `k = 0.35`, ΔE00 ≈ 9), and near 0 beyond that. Each name is scored on its own, not as a
//! posterior over the twelve names, so an object's score for a word does not depend on
//! how many other names it also resembles.

use std::fmt;
use std::str::FromStr;
use std::sync::LazyLock;

/// A CIELAB colour (D65 white, 2° observer).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Lab {
    /// Lightness L\*, 0 (black) to 100 (diffuse white).
    pub l: f64,
    /// Green (−) to red (+) axis a\*, about −128..127 for sRGB colours.
    pub a: f64,
    /// Blue (−) to yellow (+) axis b\*, about −128..127 for sRGB colours.
    pub b: f64,
}

impl Lab {
    /// Chroma C\* = √(a\*² + b\*²), same units as a\* and b\*.
    pub fn chroma(&self) -> f64 {
        self.a.hypot(self.b)
    }

    /// Hue angle h in degrees, [0, 360); 0 for a neutral colour.
    pub fn hue_deg(&self) -> f64 {
        hue_deg(self.a, self.b)
    }
}

/// sRGB → CIELAB (D65): gamma-decode to linear RGB, IEC 61966-2-1 matrix to XYZ, then
/// CIE 1976 L\*a\*b\* relative to the matrix's own white (so grey has a\* = b\* = 0).
pub fn srgb_to_lab(rgb: [u8; 3]) -> Lab {
    srgb_f64_to_lab(rgb.map(f64::from))
}

/// [`srgb_to_lab`] for channel values in 0..=255 that need not be integers (values above
/// 255 are clipped, as a sensor would).
fn srgb_f64_to_lab(rgb: [f64; 3]) -> Lab {
    const M: [[f64; 3]; 3] = [
        [0.412_456_4, 0.357_576_1, 0.180_437_5],
        [0.212_672_9, 0.715_152_2, 0.072_175_0],
        [0.019_333_9, 0.119_192_0, 0.950_304_1],
    ];
    let linear = rgb.map(|c| {
        let c = (c / 255.0).clamp(0.0, 1.0);
        if c <= 0.040_45 {
            c / 12.92
        } else {
            ((c + 0.055) / 1.055).powf(2.4)
        }
    });
    let f = |t: f64| {
        const D: f64 = 6.0 / 29.0;
        if t > D * D * D {
            t.cbrt()
        } else {
            t / (3.0 * D * D) + 4.0 / 29.0
        }
    };
    // Each XYZ component divided by the reference white's, the sum of its matrix row.
    let [fx, fy, fz] = M.map(|row| {
        let v = row[0] * linear[0] + row[1] * linear[1] + row[2] * linear[2];
        f(v / (row[0] + row[1] + row[2]))
    });
    Lab {
        l: 116.0 * fy - 16.0,
        a: 500.0 * (fx - fy),
        b: 200.0 * (fy - fz),
    }
}

fn hue_deg(a: f64, b: f64) -> f64 {
    if a == 0.0 && b == 0.0 {
        0.0
    } else {
        b.atan2(a).to_degrees().rem_euclid(360.0)
    }
}

/// The CIEDE2000 colour difference ΔE00 (kL = kC = kH = 1), as specified by Sharma, Wu
/// and Dalal (2005); about 1 is a just-noticeable difference.
pub fn ciede2000(x: &Lab, y: &Lab) -> f64 {
    const P25_7: f64 = 6_103_515_625.0; // 25^7
    let c_bar = (x.chroma() + y.chroma()) / 2.0;
    let c_bar7 = c_bar.powi(7);
    let g = 0.5 * (1.0 - (c_bar7 / (c_bar7 + P25_7)).sqrt());
    let (a1, a2) = ((1.0 + g) * x.a, (1.0 + g) * y.a);
    let (c1, c2) = (a1.hypot(x.b), a2.hypot(y.b));
    let (h1, h2) = (hue_deg(a1, x.b), hue_deg(a2, y.b));

    let dl = y.l - x.l;
    let dc = c2 - c1;
    let neutral = c1 * c2 == 0.0;
    let dh = if neutral {
        0.0
    } else {
        let d = h2 - h1;
        if d > 180.0 {
            d - 360.0
        } else if d < -180.0 {
            d + 360.0
        } else {
            d
        }
    };
    let dh_big = 2.0 * (c1 * c2).sqrt() * (dh.to_radians() / 2.0).sin();

    let l_bar = (x.l + y.l) / 2.0;
    let c_bar_p = (c1 + c2) / 2.0;
    let h_bar = if neutral {
        h1 + h2
    } else if (h1 - h2).abs() <= 180.0 {
        (h1 + h2) / 2.0
    } else if h1 + h2 < 360.0 {
        (h1 + h2 + 360.0) / 2.0
    } else {
        (h1 + h2 - 360.0) / 2.0
    };
    let cos = |deg: f64| deg.to_radians().cos();
    let t =
        1.0 - 0.17 * cos(h_bar - 30.0) + 0.24 * cos(2.0 * h_bar) + 0.32 * cos(3.0 * h_bar + 6.0)
            - 0.20 * cos(4.0 * h_bar - 63.0);
    let d_theta = 30.0 * (-((h_bar - 275.0) / 25.0).powi(2)).exp();
    let c_bar_p7 = c_bar_p.powi(7);
    let r_c = 2.0 * (c_bar_p7 / (c_bar_p7 + P25_7)).sqrt();
    let l50 = (l_bar - 50.0).powi(2);
    let s_l = 1.0 + 0.015 * l50 / (20.0 + l50).sqrt();
    let s_c = 1.0 + 0.045 * c_bar_p;
    let s_h = 1.0 + 0.015 * c_bar_p * t;
    let r_t = -(2.0 * d_theta).to_radians().sin() * r_c;

    let (tl, tc, th) = (dl / s_l, dc / s_c, dh_big / s_h);
    (tl * tl + tc * tc + th * th + r_t * tc * th)
        .max(0.0)
        .sqrt()
}

/// The eleven Berlin–Kay basic colour terms plus cyan (one of tog-sim's paints).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ColourName {
    /// Red.
    Red,
    /// Orange.
    Orange,
    /// Yellow.
    Yellow,
    /// Green.
    Green,
    /// Cyan (also teal, turquoise, aqua).
    Cyan,
    /// Blue.
    Blue,
    /// Purple (also violet, lilac, lavender).
    Purple,
    /// Pink (also magenta, fuchsia, rose).
    Pink,
    /// Brown (also tan, beige, wooden).
    Brown,
    /// Black.
    Black,
    /// Grey (also gray, silver).
    Grey,
    /// White.
    White,
}

impl ColourName {
    /// Every name, in declaration order.
    pub const ALL: [ColourName; 12] = [
        Self::Red,
        Self::Orange,
        Self::Yellow,
        Self::Green,
        Self::Cyan,
        Self::Blue,
        Self::Purple,
        Self::Pink,
        Self::Brown,
        Self::Black,
        Self::Grey,
        Self::White,
    ];

    /// The canonical English word ("red", …, "grey", "white").
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Red => "red",
            Self::Orange => "orange",
            Self::Yellow => "yellow",
            Self::Green => "green",
            Self::Cyan => "cyan",
            Self::Blue => "blue",
            Self::Purple => "purple",
            Self::Pink => "pink",
            Self::Brown => "brown",
            Self::Black => "black",
            Self::Grey => "grey",
            Self::White => "white",
        }
    }

    /// The name a single lowercase word denotes, synonyms and "-ish" forms included.
    ///
    /// Synonyms map to the basic term a speaker would accept for our objects: gray,
    /// silver → grey; violet, lilac, lavender, indigo → purple; magenta, fuchsia, rose →
    /// pink (bright red-purples, closer to tog-sim's hot pink than to its purple); teal,
    /// turquoise, aqua → cyan; navy → blue; tan, beige, wooden, wood → brown; scarlet,
    /// crimson, maroon → red; lime, olive, emerald → green; gold, golden → yellow; amber
    /// → orange; ivory, cream → white. "Reddish", "bluish", "greyish", … name their
    /// stem.
    pub fn from_word(word: &str) -> Option<ColourName> {
        if let Some(name) = Self::from_exact_word(word) {
            return Some(name);
        }
        let stem = word.strip_suffix("ish")?;
        if stem.is_empty() {
            return None;
        }
        // reddish → red, bluish → blue, purplish → purple, greenish → green
        let undoubled = stem
            .char_indices()
            .next_back()
            .filter(|&(i, c)| i > 0 && stem[..i].ends_with(c))
            .map(|(i, _)| &stem[..i]);
        Self::from_exact_word(stem)
            .or_else(|| undoubled.and_then(Self::from_exact_word))
            .or_else(|| Self::from_exact_word(&format!("{stem}e")))
    }

    fn from_exact_word(word: &str) -> Option<ColourName> {
        Some(match word {
            "red" | "scarlet" | "crimson" | "maroon" => Self::Red,
            "orange" | "amber" => Self::Orange,
            "yellow" | "gold" | "golden" => Self::Yellow,
            "green" | "lime" | "olive" | "emerald" => Self::Green,
            "cyan" | "teal" | "turquoise" | "aqua" => Self::Cyan,
            "blue" | "navy" => Self::Blue,
            "purple" | "violet" | "lilac" | "lavender" | "indigo" => Self::Purple,
            "pink" | "magenta" | "fuchsia" | "rose" => Self::Pink,
            "brown" | "tan" | "beige" | "wooden" | "wood" => Self::Brown,
            "black" => Self::Black,
            "grey" | "gray" | "silver" => Self::Grey,
            "white" | "ivory" | "cream" => Self::White,
            _ => return None,
        })
    }

    /// The prototype albedo, sRGB (see the [module docs](self)).
    pub fn prototype(self) -> [u8; 3] {
        match self {
            Self::Red => [200, 35, 35],
            Self::Orange => [235, 120, 25],
            Self::Yellow => [225, 200, 40],
            Self::Green => [40, 160, 60],
            Self::Cyan => [40, 180, 195],
            Self::Blue => [40, 70, 205],
            Self::Purple => [125, 55, 170],
            Self::Pink => [235, 120, 170],
            Self::Brown => [155, 115, 75],
            Self::Black => [20, 20, 20],
            Self::Grey => [60, 60, 60],
            Self::White => [225, 225, 225],
        }
    }
}

impl fmt::Display for ColourName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A word that [`ColourName::from_word`] does not know.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct UnknownColourName(pub String);

impl fmt::Display for UnknownColourName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "unknown colour name {:?}", self.0)
    }
}

impl std::error::Error for UnknownColourName {}

impl FromStr for ColourName {
    type Err = UnknownColourName;

    /// Trims and lowercases `s`, then [`ColourName::from_word`].
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Self::from_word(&s.trim().to_lowercase()).ok_or_else(|| UnknownColourName(s.to_owned()))
    }
}

/// Lowest shading factor a name's prototype is compared under (tog-sim's ambient term).
pub const K_MIN: f64 = 0.35;
/// Highest shading factor a name's prototype is compared under.
pub const K_MAX: f64 = 1.1;
/// Width σ of the likelihood kernel, ΔE00.
pub const SIGMA_DE: f64 = 6.0;
/// Pixels darker than this L\* are dropped (their hue is noise) unless most pixels are.
pub const DARK_L: f64 = 8.0;

const K_STEPS: usize = 76;

/// Lab of every prototype at K_STEPS shading factors evenly spaced over [K_MIN, K_MAX].
static SHADED_PROTOTYPES: LazyLock<[[Lab; K_STEPS]; 12]> = LazyLock::new(|| {
    ColourName::ALL.map(|name| {
        let p = name.prototype().map(f64::from);
        std::array::from_fn(|i| {
            let k = K_MIN + (K_MAX - K_MIN) * i as f64 / (K_STEPS - 1) as f64;
            srgb_f64_to_lab(p.map(|c| c * k))
        })
    })
});

/// What [`name_pixels`] found: the robust colour of a pixel set and how well each name
/// fits it.
#[derive(Clone, Debug, PartialEq)]
pub struct ColourEstimate {
    /// Component-wise median of the kept pixels' L\*, a\*, b\*.
    pub median: Lab,
    /// Pixels kept after dropping very dark and specular ones.
    pub pixels_used: usize,
    /// Shade-compensated ΔE00 per name, indexed like [`ColourName::ALL`].
    distances: [f64; 12],
}

impl ColourEstimate {
    /// Names a single colour (as if it were the median of a pixel set).
    pub fn from_lab(median: Lab) -> Self {
        let distances = std::array::from_fn(|i| {
            SHADED_PROTOTYPES[i]
                .iter()
                .map(|p| ciede2000(&median, p))
                .fold(f64::INFINITY, f64::min)
        });
        Self {
            median,
            pixels_used: 1,
            distances,
        }
    }

    fn empty() -> Self {
        Self {
            median: Lab::default(),
            pixels_used: 0,
            distances: [f64::INFINITY; 12],
        }
    }

    /// Smallest ΔE00 between the median and the name's prototype under any shading
    /// factor in [[`K_MIN`], [`K_MAX`]]; infinite when there were no pixels.
    pub fn distance(&self, name: ColourName) -> f64 {
        self.distances[name as usize]
    }

    /// How well `name` describes the pixels, in [0, 1]: `exp(−d²/2σ²)` of
    /// [`distance`](Self::distance), 1 for a perfect match up to shading, 0 without pixels.
    pub fn likelihood(&self, name: ColourName) -> f64 {
        let d = self.distance(name);
        (-d * d / (2.0 * SIGMA_DE * SIGMA_DE)).exp()
    }

    /// The best-fitting name (smallest distance; the earlier in [`ColourName::ALL`] on a
    /// tie), or `None` when there were no pixels.
    pub fn best(&self) -> Option<ColourName> {
        self.ranked().first().map(|&(name, _)| name)
    }

    /// Every name with its likelihood, best first; empty when there were no pixels.
    pub fn ranked(&self) -> Vec<(ColourName, f64)> {
        if self.pixels_used == 0 {
            return Vec::new();
        }
        let mut names: Vec<_> = ColourName::ALL
            .into_iter()
            .map(|n| (n, self.likelihood(n)))
            .collect();
        names.sort_by(|x, y| {
            x.1.total_cmp(&y.1)
                .reverse()
                .then(self.distance(x.0).total_cmp(&self.distance(y.0)))
        });
        names
    }
}

/// Names the colour of a set of pixels (an object's mask), robustly to shading.
///
/// Drops very dark pixels (L\* < [`DARK_L`], unless that is most of them: then the object
/// is dark and all are kept) and specular highlights (on a chromatic object, pixels more
/// than 15 L\* brighter than the median with less than half its chroma), takes the
/// component-wise median Lab of the rest, and scores each name as in the
/// [module docs](self). An empty slice gives an estimate with no best name and zero
/// likelihoods.
pub fn name_pixels(pixels: &[[u8; 3]]) -> ColourEstimate {
    let all: Vec<Lab> = pixels.iter().map(|&p| srgb_to_lab(p)).collect();
    let lit: Vec<Lab> = all.iter().copied().filter(|c| c.l >= DARK_L).collect();
    let mut kept = if 2 * lit.len() >= all.len() { lit } else { all };
    let Some(first) = median_lab(&kept) else {
        return ColourEstimate::empty();
    };
    let body_chroma = first.chroma();
    if body_chroma >= 15.0 {
        let glossy = |c: &Lab| c.l > first.l + 15.0 && c.chroma() < 0.5 * body_chroma;
        if kept.iter().any(glossy) && !kept.iter().all(glossy) {
            kept.retain(|c| !glossy(c));
        }
    }
    let median = median_lab(&kept).unwrap_or(first);
    ColourEstimate {
        pixels_used: kept.len(),
        ..ColourEstimate::from_lab(median)
    }
}

fn median_lab(colours: &[Lab]) -> Option<Lab> {
    Some(Lab {
        l: median(colours.iter().map(|c| c.l))?,
        a: median(colours.iter().map(|c| c.a))?,
        b: median(colours.iter().map(|c| c.b))?,
    })
}

fn median(values: impl Iterator<Item = f64>) -> Option<f64> {
    let mut v: Vec<f64> = values.collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const PALETTE: [(ColourName, [u8; 3]); 9] = [
        (ColourName::Red, [200, 35, 35]),
        (ColourName::Green, [40, 160, 60]),
        (ColourName::Blue, [40, 70, 205]),
        (ColourName::Yellow, [225, 200, 40]),
        (ColourName::Orange, [235, 120, 25]),
        (ColourName::Purple, [125, 55, 170]),
        (ColourName::Cyan, [40, 180, 195]),
        (ColourName::White, [225, 225, 225]),
        (ColourName::Pink, [235, 120, 170]),
    ];
    const TABLE: [u8; 3] = [165, 140, 105];

    fn lab(l: f64, a: f64, b: f64) -> Lab {
        Lab { l, a, b }
    }

    /// xorshift64*, so the noisy pixel sets are the same on every run.
    struct Rng(u64);
    impl Rng {
        fn uniform(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            (self.0.wrapping_mul(0x2545_F491_4F6C_DD1D) >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// What the renderer makes of an albedo: shading `k` jittered by ±0.05 across the
    /// patch, then ±4 levels of noise per channel, rounded and clipped.
    fn shaded_patch(albedo: [u8; 3], k: f64, seed: u64) -> Vec<[u8; 3]> {
        let mut rng = Rng(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1);
        (0..200)
            .map(|_| {
                let kk = k + 0.1 * (rng.uniform() - 0.5);
                albedo.map(|c| {
                    let v = f64::from(c) * kk + 8.0 * (rng.uniform() - 0.5);
                    v.round().clamp(0.0, 255.0) as u8
                })
            })
            .collect()
    }

    #[test]
    fn srgb_to_lab_matches_reference_values() {
        // Reference values from Bruce Lindbloom's calculator (D65, sRGB).
        for (rgb, want) in [
            ([255, 255, 255], lab(100.0, 0.0, 0.0)),
            ([0, 0, 0], lab(0.0, 0.0, 0.0)),
            ([255, 0, 0], lab(53.2408, 80.0925, 67.2032)),
            ([0, 255, 0], lab(87.7347, -86.1827, 83.1793)),
            ([0, 0, 255], lab(32.2970, 79.1875, -107.8602)),
            ([128, 128, 128], lab(53.5850, 0.0, 0.0)),
        ] {
            let got = srgb_to_lab(rgb);
            for (g, w) in [(got.l, want.l), (got.a, want.a), (got.b, want.b)] {
                assert!((g - w).abs() < 2e-3, "{rgb:?}: {got:?} vs {want:?}");
            }
        }
    }

    #[test]
    fn ciede2000_matches_sharma_2005_test_data() {
        // Table 1 of Sharma, Wu & Dalal, "The CIEDE2000 color-difference formula:
        // implementation notes, supplementary test data, and mathematical observations"
        // (Color Res. Appl. 30, 2005). Pairs 7–16 exercise the hue wrap-around cases.
        #[rustfmt::skip]
        let pairs: [([f64; 3], [f64; 3], f64); 34] = [
            ([50.0, 2.6772, -79.7751], [50.0, 0.0, -82.7485], 2.0425),
            ([50.0, 3.1571, -77.2803], [50.0, 0.0, -82.7485], 2.8615),
            ([50.0, 2.8361, -74.0200], [50.0, 0.0, -82.7485], 3.4412),
            ([50.0, -1.3802, -84.2814], [50.0, 0.0, -82.7485], 1.0000),
            ([50.0, -1.1848, -84.8006], [50.0, 0.0, -82.7485], 1.0000),
            ([50.0, -0.9009, -85.5211], [50.0, 0.0, -82.7485], 1.0000),
            ([50.0, 0.0, 0.0], [50.0, -1.0, 2.0], 2.3669),
            ([50.0, -1.0, 2.0], [50.0, 0.0, 0.0], 2.3669),
            ([50.0, 2.4900, -0.0010], [50.0, -2.4900, 0.0009], 7.1792),
            ([50.0, 2.4900, -0.0010], [50.0, -2.4900, 0.0010], 7.1792),
            ([50.0, 2.4900, -0.0010], [50.0, -2.4900, 0.0011], 7.2195),
            ([50.0, 2.4900, -0.0010], [50.0, -2.4900, 0.0012], 7.2195),
            ([50.0, -0.0010, 2.4900], [50.0, 0.0009, -2.4900], 4.8045),
            ([50.0, -0.0010, 2.4900], [50.0, 0.0010, -2.4900], 4.8045),
            ([50.0, -0.0010, 2.4900], [50.0, 0.0011, -2.4900], 4.7461),
            ([50.0, 2.5, 0.0], [50.0, 0.0, -2.5], 4.3065),
            ([50.0, 2.5, 0.0], [73.0, 25.0, -18.0], 27.1492),
            ([50.0, 2.5, 0.0], [61.0, -5.0, 29.0], 22.8977),
            ([50.0, 2.5, 0.0], [56.0, -27.0, -3.0], 31.9030),
            ([50.0, 2.5, 0.0], [58.0, 24.0, 15.0], 19.4535),
            ([50.0, 2.5, 0.0], [50.0, 3.1736, 0.5854], 1.0000),
            ([50.0, 2.5, 0.0], [50.0, 3.2972, 0.0], 1.0000),
            ([50.0, 2.5, 0.0], [50.0, 1.8634, 0.5757], 1.0000),
            ([50.0, 2.5, 0.0], [50.0, 3.2592, 0.3350], 1.0000),
            ([60.2574, -34.0099, 36.2677], [60.4626, -34.1751, 39.4387], 1.2644),
            ([63.0109, -31.0961, -5.8663], [62.8187, -29.7946, -4.0864], 1.2630),
            ([61.2901, 3.7196, -5.3901], [61.4292, 2.2480, -4.9620], 1.8731),
            ([35.0831, -44.1164, 3.7933], [35.0232, -40.0716, 1.5901], 1.8645),
            ([22.7233, 20.0904, -46.6940], [23.0331, 14.9730, -42.5619], 2.0373),
            ([36.4612, 47.8580, 18.3852], [36.2715, 50.5065, 21.2231], 1.4146),
            ([90.8027, -2.0831, 1.4410], [91.1528, -1.6435, 0.0447], 1.4441),
            ([90.9257, -0.5406, -0.9208], [88.6381, -0.8985, -0.7239], 1.5381),
            ([6.7747, -0.2908, -2.4247], [5.8714, -0.0985, -2.2286], 0.6377),
            ([2.0776, 0.0795, -1.1350], [0.9033, -0.0636, -0.5514], 0.9082),
        ];
        for (i, (p, q, want)) in pairs.iter().enumerate() {
            let (x, y) = (lab(p[0], p[1], p[2]), lab(q[0], q[1], q[2]));
            // The published values are rounded to 4 decimals.
            let got = ciede2000(&x, &y);
            assert!((got - want).abs() < 1e-4, "pair {}: {got} vs {want}", i + 1);
            let back = ciede2000(&y, &x);
            assert!((back - got).abs() < 1e-12, "pair {}: not symmetric", i + 1);
        }
        assert_eq!(
            ciede2000(&lab(40.0, 10.0, -5.0), &lab(40.0, 10.0, -5.0)),
            0.0
        );
    }

    #[test]
    fn palette_colours_are_named_under_shading() {
        for (name, albedo) in PALETTE {
            for k in [0.4, 0.7, 1.0] {
                // a flat patch, exactly as shaded
                let flat = [albedo.map(|c| (f64::from(c) * k).round() as u8)];
                let est = name_pixels(&flat);
                assert_eq!(
                    est.best(),
                    Some(name),
                    "{name} at {k} (flat): {:?}",
                    est.ranked()
                );
                // a noisy patch with shading varying across it
                let est = name_pixels(&shaded_patch(albedo, k, 7));
                assert_eq!(est.best(), Some(name), "{name} at {k}: {:?}", est.ranked());
                assert!(
                    est.likelihood(name) > 0.8,
                    "{name} at {k}: {:?}",
                    est.ranked()
                );
                for other in ColourName::ALL.into_iter().filter(|&o| o != name) {
                    assert!(
                        est.likelihood(other) < 0.5,
                        "{name} at {k} also looks {other}: {:?}",
                        est.ranked()
                    );
                }
            }
        }
    }

    #[test]
    fn palette_colours_keep_their_names_at_the_shading_extremes() {
        for (name, albedo) in PALETTE {
            for k in [K_MIN, K_MAX] {
                let est = name_pixels(&shaded_patch(albedo, k, 13));
                assert_eq!(est.best(), Some(name), "{name} at {k}: {:?}", est.ranked());
            }
        }
    }

    #[test]
    fn the_table_is_brown() {
        for k in [0.4, 0.7, 1.0] {
            let est = name_pixels(&shaded_patch(TABLE, k, 3));
            assert_eq!(
                est.best(),
                Some(ColourName::Brown),
                "k {k}: {:?}",
                est.ranked()
            );
            assert!(
                est.likelihood(ColourName::Brown) > 0.4,
                "{:?}",
                est.ranked()
            );
        }
    }

    /// A white object at half shading (sRGB 112, L\* ≈ 47) is named **white**: the grey
    /// prototype's shading curve stops at L\* ≈ 28 so that a shaded white object keeps its
    /// name (see the module docs); "grey" is left for surfaces too dark to be a shaded
    /// white.
    #[test]
    fn half_shaded_white_is_white() {
        let est = name_pixels(&shaded_patch([225, 225, 225], 0.5, 11));
        assert_eq!(est.best(), Some(ColourName::White), "{:?}", est.ranked());
        let white = est.likelihood(ColourName::White);
        assert!(white > 0.9, "{:?}", est.ranked());
        for other in ColourName::ALL
            .into_iter()
            .filter(|&o| o != ColourName::White)
        {
            assert!(
                est.likelihood(other) < 0.1 * white,
                "{other}: {:?}",
                est.ranked()
            );
        }
    }

    #[test]
    fn achromatic_names_follow_lightness() {
        let name = |v: u8| name_pixels(&[[v, v, v]]).best();
        assert_eq!(name(8), Some(ColourName::Black));
        assert_eq!(name(18), Some(ColourName::Black));
        assert_eq!(name(45), Some(ColourName::Grey));
        assert_eq!(name(90), Some(ColourName::White));
        assert_eq!(name(250), Some(ColourName::White));
    }

    #[test]
    fn outliers_do_not_move_the_estimate() {
        let mut pixels = shaded_patch([200, 35, 35], 0.7, 5);
        // a specular streak and a shadowed crease, a third of the pixels each side
        pixels.extend(std::iter::repeat_n([250, 245, 245], 60));
        pixels.extend(std::iter::repeat_n([4, 1, 1], 60));
        let est = name_pixels(&pixels);
        assert_eq!(est.best(), Some(ColourName::Red), "{:?}", est.ranked());
        assert_eq!(est.pixels_used, 200);
        assert!(est.likelihood(ColourName::Red) > 0.8, "{:?}", est.ranked());
    }

    #[test]
    fn dark_objects_keep_their_dark_pixels() {
        let est = name_pixels(&[[10, 10, 10], [12, 11, 12], [9, 10, 10], [200, 200, 200]]);
        assert_eq!(est.best(), Some(ColourName::Black));
        assert_eq!(est.pixels_used, 4);
    }

    #[test]
    fn no_pixels_no_name() {
        let est = name_pixels(&[]);
        assert_eq!(est.best(), None);
        assert!(est.ranked().is_empty());
        assert_eq!(est.likelihood(ColourName::Red), 0.0);
    }

    #[test]
    fn colour_words_and_synonyms() {
        for name in ColourName::ALL {
            assert_eq!(ColourName::from_word(name.as_str()), Some(name));
            assert_eq!(name.as_str().parse::<ColourName>(), Ok(name));
        }
        for (word, name) in [
            ("gray", ColourName::Grey),
            ("violet", ColourName::Purple),
            ("magenta", ColourName::Pink),
            ("teal", ColourName::Cyan),
            ("turquoise", ColourName::Cyan),
            ("tan", ColourName::Brown),
            ("beige", ColourName::Brown),
            ("reddish", ColourName::Red),
            ("bluish", ColourName::Blue),
            ("purplish", ColourName::Purple),
            ("greenish", ColourName::Green),
            ("greyish", ColourName::Grey),
        ] {
            assert_eq!(ColourName::from_word(word), Some(name), "{word}");
        }
        assert_eq!(" Teal ".parse::<ColourName>(), Ok(ColourName::Cyan));
        for word in ["", "ish", "box", "fish", "reddishish"] {
            assert_eq!(ColourName::from_word(word), None, "{word}");
        }
        assert!("plaid".parse::<ColourName>().is_err());
    }
}
