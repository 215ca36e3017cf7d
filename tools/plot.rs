//! Plots as PNG files, drawn with OpenCV (already a dependency, with Hershey fonts that need
//! no font files): a figure is a grid of panels; a panel has axes with ticks at 1-2-5 steps
//! and takes lines, points and bars in data units. Enough for the study's and the report's
//! figures (histograms with a fitted normal, time series, scatter plots) and no more.

use std::path::Path;

use opencv::core::{Mat, Point, Rect, Scalar, Vector, CV_8UC3};
use opencv::imgproc::{self, FONT_HERSHEY_SIMPLEX, LINE_AA};

pub const BLUE: (u8, u8, u8) = (31, 119, 180);
pub const ORANGE: (u8, u8, u8) = (255, 127, 14);
pub const RED: (u8, u8, u8) = (214, 39, 40);
pub const GREY: (u8, u8, u8) = (150, 150, 150);

fn colour(c: (u8, u8, u8)) -> Scalar {
    Scalar::new(c.2 as f64, c.1 as f64, c.0 as f64, 0.0)
}

pub struct Figure {
    image: Mat,
    panel: (i32, i32),
}

/// One panel's data-to-pixel map.
pub struct Panel<'a> {
    image: &'a mut Mat,
    area: Rect,
    x: (f64, f64),
    y: (f64, f64),
}

/// Ticks at a 1, 2 or 5 × 10ᵏ step, about five over the range.
fn ticks(lo: f64, hi: f64) -> Vec<f64> {
    let raw = (hi - lo) / 5.0;
    if !(raw > 0.0 && raw.is_finite()) {
        return vec![lo];
    }
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0].iter().map(|m| m * mag).find(|s| *s >= raw).unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|k| k as f64 * step).collect()
}

fn label(v: f64) -> String {
    let s = format!("{v:.4}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".into()
    } else {
        s.to_string()
    }
}

/// The range of some values, widened by 5 % each side (and made non-empty).
pub fn range(values: impl IntoIterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .into_iter()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(v), b.max(v)));
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = if hi > lo { 0.05 * (hi - lo) } else { 0.5 * lo.abs().max(1e-3) };
    (lo - pad, hi + pad)
}

impl Figure {
    pub fn new(rows: i32, cols: i32, panel_w: i32, panel_h: i32) -> Result<Figure, String> {
        let image = Mat::new_rows_cols_with_default(rows * panel_h, cols * panel_w, CV_8UC3, Scalar::all(255.0))
            .map_err(|e| e.message)?;
        Ok(Figure { image, panel: (panel_w, panel_h) })
    }

    /// The panel at (row, col), its frame, ticks and labels drawn.
    pub fn panel(
        &mut self,
        row: i32,
        col: i32,
        title: &str,
        xlabel: &str,
        x: (f64, f64),
        y: (f64, f64),
    ) -> Result<Panel<'_>, String> {
        let (w, h) = self.panel;
        let area = Rect::new(col * w + 62, row * h + 28, w - 80, h - 68);
        let mut p = Panel { image: &mut self.image, area, x, y };
        p.frame(title, xlabel).map_err(|e| e.message)?;
        Ok(p)
    }

    pub fn save(&self, path: &Path) -> Result<(), String> {
        match opencv::imgcodecs::imwrite(path, &self.image, &Vector::new()) {
            Ok(true) => Ok(()),
            Ok(false) => Err(format!("{}: cannot write PNG", path.display())),
            Err(e) => Err(format!("{}: {}", path.display(), e.message)),
        }
    }
}

impl Panel<'_> {
    fn px(&self, x: f64, y: f64) -> Point {
        let fx = (x - self.x.0) / (self.x.1 - self.x.0);
        let fy = (y - self.y.0) / (self.y.1 - self.y.0);
        let clamp = |v: f64| v.clamp(-1e4, 1e4) as i32;
        Point::new(
            self.area.x + clamp(fx * self.area.width as f64),
            self.area.y + self.area.height - clamp(fy * self.area.height as f64),
        )
    }

    fn text(&mut self, s: &str, at: Point, scale: f64) -> opencv::Result<()> {
        imgproc::put_text(self.image, s, at, FONT_HERSHEY_SIMPLEX, scale, colour((40, 40, 40)), 1, LINE_AA, false)
    }

    fn frame(&mut self, title: &str, xlabel: &str) -> opencv::Result<()> {
        let a = self.area;
        imgproc::rectangle(self.image, a, colour((60, 60, 60)), 1, LINE_AA, 0)?;
        for t in ticks(self.x.0, self.x.1) {
            let p = self.px(t, self.y.0);
            imgproc::line(self.image, p, Point::new(p.x, p.y - 4), colour((60, 60, 60)), 1, LINE_AA, 0)?;
            let s = label(t);
            self.text(&s, Point::new(p.x - 3 * s.len() as i32, p.y + 14), 0.35)?;
        }
        for t in ticks(self.y.0, self.y.1) {
            let p = self.px(self.x.0, t);
            imgproc::line(self.image, p, Point::new(p.x + 4, p.y), colour((60, 60, 60)), 1, LINE_AA, 0)?;
            let s = label(t);
            self.text(&s, Point::new(p.x - 6 * s.len() as i32 - 6, p.y + 4), 0.35)?;
        }
        self.text(title, Point::new(a.x, a.y - 9), 0.45)?;
        self.text(xlabel, Point::new(a.x + a.width / 2 - 3 * xlabel.len() as i32, a.y + a.height + 32), 0.4)
    }

    fn inside(&self, p: Point) -> bool {
        self.area.contains(p)
    }

    /// A polyline through the points, broken where a value is not finite.
    pub fn line(&mut self, xs: &[f64], ys: &[f64], c: (u8, u8, u8)) -> Result<(), String> {
        for (w, v) in xs.windows(2).zip(ys.windows(2)) {
            if w.iter().chain(v).all(|a| a.is_finite()) {
                let (a, b) = (self.px(w[0], v[0]), self.px(w[1], v[1]));
                if self.inside(a) || self.inside(b) {
                    imgproc::line(self.image, a, b, colour(c), 1, LINE_AA, 0).map_err(|e| e.message)?;
                }
            }
        }
        Ok(())
    }

    pub fn points(&mut self, xs: &[f64], ys: &[f64], c: (u8, u8, u8)) -> Result<(), String> {
        for (x, y) in xs.iter().zip(ys) {
            let p = self.px(*x, *y);
            if x.is_finite() && y.is_finite() && self.inside(p) {
                imgproc::circle(self.image, p, 2, colour(c), -1, LINE_AA, 0).map_err(|e| e.message)?;
            }
        }
        Ok(())
    }

    /// Bars from `edges[i]` to `edges[i + 1]` of height `heights[i]`.
    pub fn bars(&mut self, edges: &[f64], heights: &[f64], c: (u8, u8, u8)) -> Result<(), String> {
        for (e, h) in edges.windows(2).zip(heights) {
            let (a, b) = (self.px(e[0], 0.0f64.max(self.y.0)), self.px(e[1], *h));
            let r = Rect::new(a.x.min(b.x), b.y.min(a.y), (b.x - a.x).abs().max(1), (a.y - b.y).abs());
            imgproc::rectangle(self.image, r, colour(c), -1, LINE_AA, 0).map_err(|e| e.message)?;
        }
        Ok(())
    }

    /// A box at `x`, `half_width` either side: `q` are the whisker's ends, the quartiles and
    /// the median as [low, first quartile, median, third quartile, high].
    pub fn box_at(&mut self, x: f64, half_width: f64, q: [f64; 5], c: (u8, u8, u8)) -> Result<(), String> {
        let (l, r) = (self.px(x - half_width, q[1]), self.px(x + half_width, q[3]));
        let body = Rect::new(l.x.min(r.x), r.y.min(l.y), (r.x - l.x).abs().max(1), (l.y - r.y).abs().max(1));
        let draw = |p: &mut Self| -> opencv::Result<()> {
            imgproc::rectangle(p.image, body, colour(c), 2, LINE_AA, 0)?;
            let (ml, mr) = (p.px(x - half_width, q[2]), p.px(x + half_width, q[2]));
            imgproc::line(p.image, ml, mr, colour(c), 2, LINE_AA, 0)?;
            for (from, to) in [(q[0], q[1]), (q[3], q[4])] {
                let (a, b) = (p.px(x, from), p.px(x, to));
                imgproc::line(p.image, a, b, colour(c), 1, LINE_AA, 0)?;
                let (e1, e2) = (p.px(x - half_width / 2.0, from), p.px(x + half_width / 2.0, from));
                imgproc::line(p.image, e1, e2, colour(c), 1, LINE_AA, 0)?;
            }
            Ok(())
        };
        draw(self).map_err(|e| e.message)
    }

    /// Names and colours in the panel's top-left corner.
    pub fn legend(&mut self, entries: &[(&str, (u8, u8, u8))]) -> Result<(), String> {
        for (i, (name, c)) in entries.iter().enumerate() {
            let y = self.area.y + 14 + 14 * i as i32;
            let x = self.area.x + 8;
            imgproc::line(self.image, Point::new(x, y - 4), Point::new(x + 16, y - 4), colour(*c), 2, LINE_AA, 0)
                .map_err(|e| e.message)?;
            self.text(name, Point::new(x + 22, y), 0.35).map_err(|e| e.message)?;
        }
        Ok(())
    }

    /// A note in the panel's top-right corner.
    pub fn note(&mut self, s: &str) -> Result<(), String> {
        let at = Point::new(self.area.x + self.area.width - 6 * s.len() as i32 - 6, self.area.y + 14);
        self.text(s, at, 0.35).map_err(|e| e.message)
    }
}

/// A histogram with the normal of the same mean and σ over it, scaled to the counts.
pub fn histogram_with_normal(
    fig: &mut Figure,
    row: i32,
    col: i32,
    title: &str,
    unit: &str,
    values: &[f64],
) -> Result<(), String> {
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n.max(1.0);
    let std = (values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0)).sqrt();
    let (lo, hi) = range(values.iter().copied().chain([mean - 3.5 * std, mean + 3.5 * std]));
    let bins = 30;
    let width = (hi - lo) / bins as f64;
    let mut counts = vec![0.0; bins];
    for v in values {
        counts[(((v - lo) / width) as usize).min(bins - 1)] += 1.0;
    }
    let edges: Vec<f64> = (0..=bins).map(|k| lo + k as f64 * width).collect();
    let top = counts.iter().cloned().fold(0.0, f64::max) * 1.15 + 1.0;
    let mut p = fig.panel(row, col, title, unit, (lo, hi), (0.0, top))?;
    p.bars(&edges, &counts, (158, 202, 225))?;
    let xs: Vec<f64> = (0..=200).map(|k| lo + (hi - lo) * k as f64 / 200.0).collect();
    let ys: Vec<f64> =
        xs.iter().map(|x| n * width * posewatch_stages::study::stats::normal_pdf(*x, mean, std.max(1e-12))).collect();
    p.line(&xs, &ys, RED)?;
    p.note(&format!("mean {} sd {}", label(mean), label(std)))
}
