//! Helpers shared by the benchmark and tool examples (not an example itself).

#![allow(dead_code)]

use indicatif::{ProgressBar, ProgressStyle};

/// Logs to stderr at `RUST_LOG` (default `warn`).
///
/// With `TOG_SPAN_TIMES=1`, every span the filter lets through also logs its busy and
/// idle time when it closes: `RUST_LOG=tog_core::tognet=trace TOG_SPAN_TIMES=1` times
/// TOGNet's detection phases (`target_cloud`, `filter_scene`, `crop`, `infer`,
/// `free_nms`, and the whole `tognet_detect`).
pub fn init_tracing() {
    let spans = if std::env::var_os("TOG_SPAN_TIMES").is_some_and(|v| v != "0") {
        tracing_subscriber::fmt::format::FmtSpan::CLOSE
    } else {
        tracing_subscriber::fmt::format::FmtSpan::NONE
    };
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "warn".into()),
        )
        .with_span_events(spans)
        .with_writer(std::io::stderr)
        .init();
}

/// TOGNet with the weights at `path` (a user's or `train_tognet`'s safetensors), or the
/// weights shipped with tog-core when there is none: the examples' `--weights`.
pub fn tognet_weights(path: Option<&std::path::Path>) -> anyhow::Result<tog::core::tognet::TogNet> {
    Ok(match path {
        Some(p) => tog::core::tognet::TogNet::load(p)?,
        None => tog::core::tognet::TogNet::pretrained()?,
    })
}

/// A progress bar over `len` items named `unit`, ticking on its own.
pub fn progress(len: u64, unit: &str) -> anyhow::Result<ProgressBar> {
    let bar = ProgressBar::new(len);
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "{{spinner}} [{{elapsed_precise}}] {{bar:30}} {{pos}}/{{len}} {unit} (eta {{eta}}) {{msg}}"
        ))?
        .progress_chars("=> "),
    );
    bar.enable_steady_tick(std::time::Duration::from_millis(200));
    Ok(bar)
}

/// `i/n` of `--shard`.
pub fn parse_shard(s: &str) -> Result<(u32, u32), String> {
    let (i, n) = s
        .split_once('/')
        .ok_or_else(|| format!("expected i/n (e.g. 0/4), got `{s}`"))?;
    let (i, n): (u32, u32) = (
        i.trim()
            .parse()
            .map_err(|e| format!("shard index `{i}`: {e}"))?,
        n.trim()
            .parse()
            .map_err(|e| format!("shard count `{n}`: {e}"))?,
    );
    if n == 0 || i >= n {
        return Err(format!("need 0 <= i < n, got {i}/{n}"));
    }
    Ok((i, n))
}

/// Peak resident memory of this process (Linux `VmHWM`), MiB.
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let kb: f64 = status
        .lines()
        .find(|l| l.starts_with("VmHWM:"))?
        .split_whitespace()
        .nth(1)?
        .parse()
        .ok()?;
    Some(kb / 1024.0)
}

/// 5 × 7 glyphs for the plot labels (digits, upper-case letters and `.-_:/%=`), one
/// byte per row, bit 4 the leftmost pixel.
fn glyph(c: char) -> [u8; 7] {
    match c.to_ascii_uppercase() {
        '0' => [14, 17, 19, 21, 25, 17, 14],
        '1' => [4, 12, 4, 4, 4, 4, 14],
        '2' => [14, 17, 1, 2, 4, 8, 31],
        '3' => [31, 2, 4, 2, 1, 17, 14],
        '4' => [2, 6, 10, 18, 31, 2, 2],
        '5' => [31, 16, 30, 1, 1, 17, 14],
        '6' => [6, 8, 16, 30, 17, 17, 14],
        '7' => [31, 1, 2, 4, 8, 8, 8],
        '8' => [14, 17, 17, 14, 17, 17, 14],
        '9' => [14, 17, 17, 15, 1, 2, 12],
        'A' => [14, 17, 17, 31, 17, 17, 17],
        'B' => [30, 17, 17, 30, 17, 17, 30],
        'C' => [14, 17, 16, 16, 16, 17, 14],
        'D' => [28, 18, 17, 17, 17, 18, 28],
        'E' => [31, 16, 16, 30, 16, 16, 31],
        'F' => [31, 16, 16, 30, 16, 16, 16],
        'G' => [14, 17, 16, 23, 17, 17, 15],
        'H' => [17, 17, 17, 31, 17, 17, 17],
        'I' => [14, 4, 4, 4, 4, 4, 14],
        'J' => [7, 2, 2, 2, 2, 18, 12],
        'K' => [17, 18, 20, 24, 20, 18, 17],
        'L' => [16, 16, 16, 16, 16, 16, 31],
        'M' => [17, 27, 21, 21, 17, 17, 17],
        'N' => [17, 17, 25, 21, 19, 17, 17],
        'O' => [14, 17, 17, 17, 17, 17, 14],
        'P' => [30, 17, 17, 30, 16, 16, 16],
        'Q' => [14, 17, 17, 17, 21, 18, 13],
        'R' => [30, 17, 17, 30, 20, 18, 17],
        'S' => [15, 16, 16, 14, 1, 1, 30],
        'T' => [31, 4, 4, 4, 4, 4, 4],
        'U' => [17, 17, 17, 17, 17, 17, 14],
        'V' => [17, 17, 17, 17, 17, 10, 4],
        'W' => [17, 17, 17, 21, 21, 21, 10],
        'X' => [17, 17, 10, 4, 10, 17, 17],
        'Y' => [17, 17, 17, 10, 4, 4, 4],
        'Z' => [31, 1, 2, 4, 8, 16, 31],
        '.' => [0, 0, 0, 0, 0, 12, 12],
        '-' => [0, 0, 0, 31, 0, 0, 0],
        '_' => [0, 0, 0, 0, 0, 0, 31],
        ':' => [0, 12, 12, 0, 12, 12, 0],
        '/' => [1, 1, 2, 4, 8, 16, 16],
        '%' => [24, 25, 2, 4, 8, 19, 3],
        '=' => [0, 0, 31, 0, 31, 0, 0],
        _ => [0; 7],
    }
}

/// Saves a picture, creating its folder.
pub fn save_png(img: &image::RgbImage, path: &std::path::Path) -> anyhow::Result<()> {
    if let Some(dir) = path.parent() {
        std::fs::create_dir_all(dir)?;
    }
    img.save(path)?;
    Ok(())
}

/// Draws `text` with its top-left corner at (x, y), `scale` pixels per font pixel.
pub fn draw_text(
    img: &mut image::RgbImage,
    x: i64,
    y: i64,
    text: &str,
    color: [u8; 3],
    scale: i64,
) {
    for (k, c) in text.chars().enumerate() {
        let g = glyph(c);
        for (row, bits) in g.iter().enumerate() {
            for col in 0..5 {
                if bits & (16 >> col) == 0 {
                    continue;
                }
                for dy in 0..scale {
                    for dx in 0..scale {
                        let px = x + (k as i64 * 6 + col) * scale + dx;
                        let py = y + row as i64 * scale + dy;
                        if px >= 0
                            && py >= 0
                            && (px as u32) < img.width()
                            && (py as u32) < img.height()
                        {
                            img.put_pixel(px as u32, py as u32, image::Rgb(color));
                        }
                    }
                }
            }
        }
    }
}

fn draw_line(img: &mut image::RgbImage, a: (f64, f64), b: (f64, f64), color: [u8; 3]) {
    let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
    for i in 0..=n {
        let t = i as f64 / n as f64;
        let (x, y) = (a.0 + t * (b.0 - a.0), a.1 + t * (b.1 - a.1));
        for (dx, dy) in [(0, 0), (1, 0), (0, 1)] {
            let (px, py) = (x.round() as i64 + dx, y.round() as i64 + dy);
            if px >= 0 && py >= 0 && (px as u32) < img.width() && (py as u32) < img.height() {
                img.put_pixel(px as u32, py as u32, image::Rgb(color));
            }
        }
    }
}

/// A line chart of the columns of a `train_tognet` loss CSV (`step,…,total,terms…,val_ap`):
/// the losses against the step on a log scale (left), the validation AP (right axis).
pub fn plot_loss_csv(csv: &std::path::Path, png: &std::path::Path) -> anyhow::Result<()> {
    let text = std::fs::read_to_string(csv)?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap_or_default().split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name);
    let step_col =
        col("step").ok_or_else(|| anyhow::anyhow!("{}: no step column", csv.display()))?;
    let total_col =
        col("total").ok_or_else(|| anyhow::anyhow!("{}: no total column", csv.display()))?;
    let val_col = col("val_ap");
    let series: Vec<usize> = (total_col..header.len())
        .filter(|&c| Some(c) != val_col)
        .collect();
    let mut data: Vec<Vec<(f64, f64)>> = vec![Vec::new(); series.len()];
    let mut val: Vec<(f64, f64)> = Vec::new();
    for l in lines {
        let f: Vec<&str> = l.split(',').collect();
        let Some(step) = f.get(step_col).and_then(|s| s.parse::<f64>().ok()) else {
            continue;
        };
        for (k, &c) in series.iter().enumerate() {
            if let Some(v) = f
                .get(c)
                .and_then(|s| s.parse::<f64>().ok())
                .filter(|v| *v > 0.0)
            {
                data[k].push((step, v));
            }
        }
        if let Some(v) = val_col
            .and_then(|c| f.get(c))
            .and_then(|s| s.parse::<f64>().ok())
        {
            val.push((step, v));
        }
    }
    // the legend goes right of the plot (and of the AP axis), where no curve runs
    let (w, h) = (1080u32, 520u32);
    let (left, right, top, bottom) = (70.0, 830.0, 30.0, 470.0);
    let legend_x = right as i64 + 64;
    let mut img = image::RgbImage::from_pixel(w, h, image::Rgb([255, 255, 255]));
    let max_step = data
        .iter()
        .flatten()
        .chain(&val)
        .map(|p| p.0)
        .fold(1.0, f64::max);
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for p in data.iter().flatten() {
        lo = lo.min(p.1.log10());
        hi = hi.max(p.1.log10());
    }
    if !lo.is_finite() {
        (lo, hi) = (-1.0, 1.0);
    }
    let (lo, hi) = (lo.floor(), hi.ceil().max(lo.floor() + 1.0));
    let sx = |s: f64| left + (right - left) * s / max_step;
    let sy = |v: f64| bottom - (bottom - top) * (v.log10() - lo) / (hi - lo);
    let grey = [200, 200, 200];
    let black = [0, 0, 0];
    for e in (lo as i64)..=(hi as i64) {
        let y = bottom - (bottom - top) * (e as f64 - lo) / (hi - lo);
        draw_line(&mut img, (left, y), (right, y), grey);
        draw_text(&mut img, 8, y as i64 - 7, &format!("1E{e}"), black, 2);
    }
    draw_line(&mut img, (left, top), (left, bottom), black);
    draw_line(&mut img, (left, bottom), (right, bottom), black);
    for k in 0..=4 {
        let s = max_step * k as f64 / 4.0;
        draw_text(
            &mut img,
            sx(s) as i64 - 10,
            bottom as i64 + 8,
            &format!("{s:.0}"),
            black,
            2,
        );
    }
    draw_text(
        &mut img,
        (right - 60.0) as i64,
        bottom as i64 + 30,
        "STEP",
        black,
        2,
    );
    let colors = [
        [0, 0, 0],
        [31, 119, 180],
        [255, 127, 14],
        [44, 160, 44],
        [214, 39, 40],
        [148, 103, 189],
    ];
    for (k, pts) in data.iter().enumerate() {
        let c = colors[k % colors.len()];
        for p in pts.windows(2) {
            draw_line(
                &mut img,
                (sx(p[0].0), sy(p[0].1)),
                (sx(p[1].0), sy(p[1].1)),
                c,
            );
        }
        draw_text(
            &mut img,
            legend_x,
            top as i64 + 4 + 18 * k as i64,
            header[series[k]],
            c,
            2,
        );
    }
    if !val.is_empty() {
        let c = [227, 119, 194];
        let vy = |v: f64| bottom - (bottom - top) * v / 100.0;
        for p in val.windows(2) {
            draw_line(
                &mut img,
                (sx(p[0].0), vy(p[0].1)),
                (sx(p[1].0), vy(p[1].1)),
                c,
            );
        }
        for p in &val {
            for d in -3..=3 {
                draw_line(
                    &mut img,
                    (sx(p.0) + d as f64, vy(p.1) - 3.0),
                    (sx(p.0) + d as f64, vy(p.1) + 3.0),
                    c,
                );
            }
        }
        for v in [0, 50, 100] {
            draw_text(
                &mut img,
                right as i64 + 8,
                vy(f64::from(v)) as i64 - 7,
                &format!("{v}"),
                c,
                2,
            );
        }
        draw_text(
            &mut img,
            legend_x,
            top as i64 + 4 + 18 * data.len() as i64,
            "VAL AP %",
            c,
            2,
        );
    }
    img.save(png)?;
    Ok(())
}

/// `base` with the fields that the JSON object `changes` names set to its values.
pub fn with_changes<T: serde::Serialize + serde::de::DeserializeOwned>(
    base: &T,
    changes: &str,
    flag: &str,
) -> anyhow::Result<T> {
    let bad = |e: &dyn std::fmt::Display| anyhow::anyhow!("{flag} {changes:?}: {e}");
    let mut value = serde_json::to_value(base).map_err(|e| bad(&e))?;
    let changes: serde_json::Value = serde_json::from_str(changes).map_err(|e| bad(&e))?;
    let (Some(fields), Some(set)) = (value.as_object_mut(), changes.as_object()) else {
        anyhow::bail!("{flag} {changes}: expected a JSON object of fields to change");
    };
    for (k, v) in set {
        fields.insert(k.clone(), v.clone());
    }
    serde_json::from_value(value).map_err(|e| bad(&e))
}

/// How a target's mask matches one object's visible pixels.
#[derive(Clone, Copy, Debug, Default)]
pub struct MaskScore {
    /// Fraction of the mask's pixels on the object (0 for an empty mask).
    pub precision: f64,
    /// Intersection over union with the object's visible pixels.
    pub iou: f64,
}

impl MaskScore {
    /// `mask` against object `id` of `labels` (the label image shows `id + 1`).
    pub fn of(mask: &tog::core::Mask, labels: &tog::core::LabelImage, id: u16) -> Self {
        let (mut on, mut all) = (0usize, 0usize);
        for (u, v) in mask.pixels() {
            all += 1;
            on += usize::from(labels.get(u, v) == Some(id + 1));
        }
        if all == 0 {
            return Self::default();
        }
        Self {
            precision: on as f64 / all as f64,
            iou: on as f64 / (all + labels.count_of(id) - on).max(1) as f64,
        }
    }

    /// At least half of the mask lies on the object.
    pub fn correct(&self) -> bool {
        self.precision >= 0.5
    }
}
