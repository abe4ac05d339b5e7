//! Plots as SVG, written directly.
//!
//! `plotters` lays out text with a font backend (a font file or the system's
//! fonts), which a server without fonts does not have; an SVG `<text>` is
//! laid out by the browser, so the few plot types the dashboard needs are
//! written here: linear or log axes with labelled ticks, points with error
//! bars, polylines, a legend.

use std::fmt::Write;

/// A plot's canvas: its size, its margins, and where its legend goes.
#[derive(Clone, Copy)]
struct Frame {
    width: f64,
    /// The least height; a long legend makes it taller.
    height: f64,
    left: f64,
    right: f64,
    top: f64,
    bottom: f64,
    /// The legend in the right-hand column (else below the plot).
    legend_right: bool,
}

/// A figure: the plot across the whole width, its legend below it in as
/// many columns as its labels allow.
const MAIN: Frame = Frame {
    width: 720.0,
    height: 370.0,
    left: 78.0,
    right: 18.0,
    top: 36.0,
    bottom: 56.0,
    legend_right: false,
};

/// A figure with an inset: the right-hand column holds the legend and,
/// below it, the inset.
const MAIN_WITH_INSET: Frame = Frame {
    width: 800.0,
    height: 420.0,
    left: 78.0,
    right: 290.0,
    top: 36.0,
    bottom: 56.0,
    legend_right: true,
};

/// An inset, drawn in the figure's right-hand column below its legend.
const INSET: Frame = Frame {
    width: 280.0,
    height: 230.0,
    left: 62.0,
    right: 12.0,
    top: 30.0,
    bottom: 46.0,
    legend_right: false,
};

/// Height of one legend row.
const ROW: f64 = 18.0;

/// Okabe–Ito (colour-blind safe) first, then darker and lighter shades.
const COLOURS: [&str; 12] = [
    "#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000", "#8C564B",
    "#7F7F7F", "#BCBD22", "#17BECF", "#9467BD",
];

#[derive(Clone, Debug, Default)]
pub struct Series {
    pub label: String,
    /// `(x, y, error of y)`.
    pub points: Vec<(f64, f64, Option<f64>)>,
    /// Join the points with a line.
    pub connect: bool,
    /// A fitted curve: a line without markers.
    pub fit_line: bool,
}

#[derive(Clone, Debug, Default)]
pub struct Plot {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub x_log: bool,
    pub y_log: bool,
    pub series: Vec<Series>,
    /// Shown in place of the data when no point is drawn: what is missing.
    pub missing: String,
    /// What the figure shows, kept in the SVG (`<desc>`) for files and the API.
    pub caption: String,
    /// A smaller plot drawn beside this one (below the legend).
    pub inset: Option<Box<Plot>>,
    /// Shown on the figure, in red under its title, when what it draws
    /// is flagged: the flags' codes.
    pub flag: String,
}

struct Axis {
    log: bool,
    lo: f64,
    hi: f64,
    from: f64,
    to: f64,
}

impl Axis {
    fn new(values: &[f64], log: bool, from: f64, to: f64) -> Axis {
        let usable: Vec<f64> = values
            .iter()
            .copied()
            .filter(|v| v.is_finite() && (!log || *v > 0.0))
            .map(|v| if log { v.log10() } else { v })
            .collect();
        let (mut lo, mut hi) = usable
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        if !lo.is_finite() {
            (lo, hi) = (0.0, 1.0);
        }
        if hi - lo < 1e-12 {
            let pad = if lo.abs() > 0.0 { 0.1 * lo.abs() } else { 0.5 };
            lo -= pad;
            hi += pad;
        }
        if log && hi - lo <= LABELLED_DECADES {
            // From the 1-2-5 tick below the data to the one above it, so
            // that every point lies between two labelled ticks.
            lo = nice_125(lo, true);
            hi = nice_125(hi, false);
            let pad = 0.02 * (hi - lo);
            return Axis {
                log,
                lo: lo - pad,
                hi: hi + pad,
                from,
                to,
            };
        }
        let pad = 0.05 * (hi - lo);
        Axis {
            log,
            lo: lo - pad,
            hi: hi + pad,
            from,
            to,
        }
    }

    fn map(&self, v: f64) -> Option<f64> {
        if !v.is_finite() || (self.log && v <= 0.0) {
            return None;
        }
        let u = if self.log { v.log10() } else { v };
        Some(self.from + (u - self.lo) / (self.hi - self.lo) * (self.to - self.from))
    }

    /// Tick values and their labels.
    fn ticks(&self) -> Vec<(f64, String)> {
        if self.log {
            // Up to LABELLED_DECADES of data (the snapping to 1-2-5 ends adds
            // less than one): every decade and 2 and 5 times it, so
            // that neighbouring labels are at most a factor 2.5 apart; wider,
            // the decades (thinned to at most 8).
            let (a, b) = (self.lo.floor() as i32, self.hi.ceil() as i32);
            let within = |v: f64| v.log10() >= self.lo && v.log10() <= self.hi;
            let choices: &[&[f64]] = if self.hi - self.lo <= LABELLED_DECADES + 1.0 {
                &[&[1.0, 2.0, 5.0]]
            } else {
                &[&[1.0], &[1.0, 2.0, 5.0]]
            };
            for &mantissas in choices {
                let ticks: Vec<(f64, String)> = (a..=b)
                    .flat_map(|e| mantissas.iter().map(move |&m| (m, e)))
                    .filter(|&(m, e)| within(m * 10f64.powi(e)))
                    .map(|(m, e)| (m * 10f64.powi(e), format_log_tick(m, e)))
                    .collect();
                if ticks.len() >= 2 || mantissas.len() == 3 {
                    let step = if mantissas.len() == 3 {
                        1
                    } else {
                        ticks.len().div_ceil(8).max(1)
                    };
                    return ticks.into_iter().step_by(step).collect();
                }
            }
        }
        let span = self.hi - self.lo;
        let raw = span / 6.0;
        let magnitude = 10f64.powf(raw.log10().floor());
        let step = [1.0, 2.0, 5.0, 10.0]
            .iter()
            .map(|m| m * magnitude)
            .find(|s| *s >= raw)
            .unwrap_or(10.0 * magnitude);
        let mut v = (self.lo / step).ceil() * step;
        let mut out = Vec::new();
        while v <= self.hi + 1e-9 * step {
            out.push((v, format_number(v, step)));
            v += step;
        }
        out
    }
}

/// Log axes spanning at most this many decades label 2 and 5 times each
/// decade too (a point is then read between labels a factor 2.5 apart at
/// most); wider ones label the decades.
const LABELLED_DECADES: f64 = 4.0;

/// `u` (a log10) moved to the nearest 1, 2 or 5 times a power of ten,
/// down or up.
fn nice_125(u: f64, down: bool) -> f64 {
    let decade = u.floor();
    let steps = [0.0, 2f64.log10(), 5f64.log10(), 1.0];
    let within = u - decade;
    let pick = if down {
        steps.iter().copied().rfind(|&s| s <= within + 1e-12)
    } else {
        steps.iter().copied().find(|&s| s >= within - 1e-12)
    };
    decade + pick.unwrap_or(if down { 0.0 } else { 1.0 })
}

/// `m x 10^e` as a label; powers of ten far from 1 as `10^e`, written
/// with a superscript when rendered.
fn format_log_tick(m: f64, e: i32) -> String {
    if (-2..=3).contains(&e) {
        let v = m * 10f64.powi(e);
        let decimals = (-e).max(0) as usize;
        return format!("{v:.decimals$}");
    }
    if m == 1.0 {
        format!("10^{e}")
    } else {
        format!("{m}x10^{e}")
    }
}

/// A tick label as SVG text content, with `10^e` as a superscript.
fn tick_text(label: &str) -> String {
    match label.split_once("10^") {
        Some((head, exponent)) => format!(
            r#"{}10<tspan dy="-5" font-size="9">{}</tspan>"#,
            escape(head),
            escape(exponent)
        ),
        None => escape(label),
    }
}

fn format_number(v: f64, step: f64) -> String {
    let v = if v.abs() < step * 1e-9 { 0.0 } else { v };
    let decimals = (-step.log10().floor()).max(0.0) as usize;
    format!("{v:.decimals$}")
}

/// Text as SVG/XML character data.
pub(super) fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// The names the code writes in ASCII, as a physicist writes them (whole
/// words only; `_` and `^` then make sub- and superscripts).
const SYMBOLS: [(&str, &str); 13] = [
    ("tau", "τ"),
    ("chi4", "χ_4"),
    ("xi", "ξ"),
    ("gamma", "γ"),
    ("delta", "δ"),
    ("nu", "ν"),
    ("lambda", "λ"),
    ("mu", "μ"),
    ("v0", "v_0"),
    ("p0", "p_0"),
    ("a0", "a_0"),
    ("vc", "v_c"),
    ("Fs", "F_s"),
];

/// `s` with each whole word of `SYMBOLS` replaced.
fn symbols(s: &str) -> String {
    let mut out = String::new();
    let mut word = String::new();
    let flush = |word: &mut String, out: &mut String| {
        let w = std::mem::take(word);
        out.push_str(SYMBOLS.iter().find(|(a, _)| *a == w).map_or(&w, |(_, b)| b));
    };
    for c in s.chars() {
        if c.is_ascii_alphanumeric() {
            word.push(c);
        } else {
            flush(&mut word, &mut out);
            out.push(c);
        }
    }
    flush(&mut word, &mut out);
    out
}

/// A label as a physicist writes it: the names of `SYMBOLS` as symbols,
/// `_x` or `_{xy}` a subscript, `^x` or `^{xy}` a superscript (the token
/// runs to the next character that is not a letter, digit or `'`; a
/// superscript may start with `-`), everything else as written; escaped.
pub(super) fn rich(s: &str) -> String {
    let mut out = String::new();
    // A difference takes a minus sign, not a hyphen.
    let s = symbols(
        &s.replace("gamma_prime", "gamma'")
            .replace("chi4_peak", "χ_{4,peak}")
            .replace("chi4_inf", "χ_{4,∞}")
            .replace("tau_inf", "τ_{∞}")
            .replace(" - ", " − "),
    );
    let mut chars = s.chars().peekable();
    while let Some(c) = chars.next() {
        let shift = match c {
            '_' => "sub",
            '^' => "super",
            _ => {
                out.push_str(&escape(&c.to_string()));
                continue;
            }
        };
        let mut token = String::new();
        if chars.peek() == Some(&'{') {
            chars.next();
            for c in chars.by_ref() {
                if c == '}' {
                    break;
                }
                token.push(c);
            }
        } else {
            while let Some(&c) = chars.peek() {
                if !(c.is_alphanumeric() || c == '\'' || c == '-' && token.is_empty()) {
                    break;
                }
                token.push(c);
                chars.next();
            }
        }
        if token.is_empty() {
            out.push(c);
        } else {
            let _ = write!(
                out,
                r#"<tspan baseline-shift="{shift}" font-size="75%">{}</tspan>"#,
                escape(&token)
            );
        }
    }
    out
}

/// `text` in lines of at most `width` characters, broken at spaces (a
/// longer word stands alone).
fn wrap(text: &str, width: usize) -> Vec<String> {
    let mut lines: Vec<String> = Vec::new();
    for word in text.split(' ') {
        match lines.last_mut() {
            Some(line) if line.chars().count() + 1 + word.chars().count() <= width => {
                line.push(' ');
                line.push_str(word);
            }
            _ => lines.push(word.to_string()),
        }
    }
    lines
}

/// The y axis's ticks with their grid lines across `x0..x1`.
fn y_grid(svg: &mut String, y: &Axis, x0: f64, x1: f64) {
    for (v, label) in y.ticks() {
        if let Some(py) = y.map(v) {
            let _ = write!(
                svg,
                r##"<line x1="{x0}" y1="{py:.1}" x2="{x1}" y2="{py:.1}" stroke="#ddd"/><text x="{}" y="{:.1}" text-anchor="end">{}</text>"##,
                x0 - 6.0,
                py + 4.0,
                tick_text(&label)
            );
        }
    }
}

/// The y axis's label, turned, beside the plot from `y0` to `y1`.
fn y_label(svg: &mut String, label: &str, y0: f64, y1: f64) {
    let _ = write!(
        svg,
        r##"<text transform="translate(18 {:.1}) rotate(-90)" text-anchor="middle">{}</text>"##,
        (y0 + y1) / 2.0,
        rich(label)
    );
}

impl Plot {
    /// The number of data points that will be drawn (markers, not fit lines).
    pub fn point_count(&self) -> usize {
        self.series
            .iter()
            .filter(|s| !s.fit_line)
            .map(|s| s.points.len())
            .sum()
    }

    pub fn render(&self) -> String {
        let frame = if self.inset.is_some() {
            MAIN_WITH_INSET
        } else {
            MAIN
        };
        self.draw(frame, None)
    }

    /// The legend's columns below a plot on frame `f`: as many as labels
    /// of the longest one's width fit across it.
    fn legend_columns(&self, f: Frame) -> usize {
        let longest = self
            .series
            .iter()
            .map(|s| {
                s.label
                    .chars()
                    .filter(|c| !matches!(c, '_' | '^' | '{' | '}'))
                    .count()
            })
            .max()
            .unwrap_or(0);
        let column = 30.0 + 6.6 * longest as f64;
        (((f.width - f.left) / column).floor() as usize).clamp(1, self.series.len().max(1))
    }

    /// The height of the canvas: the frame's, or more for the legend (and
    /// the inset beside it).
    fn height(&self, f: Frame) -> f64 {
        if f.legend_right {
            let rows = ROW * self.series.len() as f64;
            let inset = self.inset.as_ref().map_or(0.0, |i| i.height(INSET) + 8.0);
            f.height.max(f.top + rows + 24.0 + inset)
        } else {
            let columns = self.legend_columns(f);
            let rows = self.series.len().div_ceil(columns);
            f.height + ROW * rows as f64 + if rows > 0 { 12.0 } else { 0.0 }
        }
    }

    /// The SVG of the plot on frame `f`; placed at `at` inside another
    /// plot's SVG when it is an inset.
    fn draw(&self, f: Frame, at: Option<(f64, f64)>) -> String {
        let width = f.width;
        let height = self.height(f);
        // The plot's own area: above a legend below it, if any.
        let plot_height = if f.legend_right { height } else { f.height };
        let (x, y) = self.axes(f, plot_height);
        let mut svg = String::new();
        self.write_head(&mut svg, f, height, at);
        let (x0, x1, y0, y1) = (f.left, width - f.right, plot_height - f.bottom, f.top);
        self.write_frame(&mut svg, &x, &y, (x0, x1, y0, y1), plot_height);
        if self.point_count() == 0 {
            let missing = if self.missing.is_empty() {
                "no data yet"
            } else {
                &self.missing
            };
            write_missing(&mut svg, missing, (x0, x1, y0, y1));
        }
        // Data, and a legend entry per series (below the plot: in columns
        // of equal width).
        let columns = self.legend_columns(f);
        let column = (width - f.left) / columns as f64;
        for (k, s) in self.series.iter().enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            s.write_data(&mut svg, colour, (&x, &y), (y0, y1));
            // Legend: beside the plot, or below it in columns.
            let (lx, ly) = if f.legend_right {
                (width - f.right + 12.0, f.top + 8.0 + ROW * k as f64)
            } else {
                (
                    f.left - 22.0 + column * (k % columns) as f64,
                    plot_height + 8.0 + ROW * (k / columns) as f64,
                )
            };
            s.write_legend_entry(&mut svg, colour, lx, ly);
        }
        if let Some(inset) = &self.inset {
            let at = (
                width - f.right + 6.0,
                f.top + ROW * self.series.len() as f64 + 16.0,
            );
            svg.push_str(&inset.draw(INSET, Some(at)));
        }
        svg.push_str("</svg>");
        svg
    }

    /// The x and y axes over every point (and error bar) of the series, on
    /// frame `f` with the plot's area `plot_height` high.
    fn axes(&self, f: Frame, plot_height: f64) -> (Axis, Axis) {
        let xs: Vec<f64> = self
            .series
            .iter()
            .flat_map(|s| s.points.iter().map(|p| p.0))
            .collect();
        let ys: Vec<f64> = self
            .series
            .iter()
            .flat_map(|s| {
                s.points.iter().flat_map(|&(_, y, e)| {
                    let e = e.unwrap_or(0.0);
                    [y, y - e, y + e]
                })
            })
            .filter(|y| !self.y_log || *y > 0.0)
            .collect();
        let x = Axis::new(&xs, self.x_log, f.left, f.width - f.right);
        let y = Axis::new(&ys, self.y_log, plot_height - f.bottom, f.top);
        (x, y)
    }

    /// The opening `<svg>` (of a figure, or of an inset at `at`), the
    /// background, the caption, the title and the flag line.
    fn write_head(&self, svg: &mut String, f: Frame, height: f64, at: Option<(f64, f64)>) {
        let width = f.width;
        let title = escape(&self.title);
        match at {
            None => {
                let _ = write!(
                    svg,
                    r##"<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {width} {height}" width="{width}" height="{height}" font-family="sans-serif" font-size="12" role="img" aria-label="{title}"><title>{title}</title>"##
                );
            }
            Some((ax, ay)) => {
                let _ = write!(
                    svg,
                    r##"<svg class="inset" x="{ax:.1}" y="{ay:.1}" width="{width}" height="{height}" viewBox="0 0 {width} {height}" aria-label="{title}">"##
                );
            }
        }
        let _ = write!(
            svg,
            r##"<rect width="{width}" height="{height}" fill="#fff"/>"##
        );
        if !self.caption.is_empty() {
            let _ = write!(svg, "<desc>{}</desc>", escape(&self.caption));
        }
        let _ = write!(
            svg,
            r##"<text x="{}" y="20" font-size="14" font-weight="bold">{}</text>"##,
            f.left,
            rich(&self.title)
        );
        if !self.flag.is_empty() {
            // One line between the title and the plot, cut to the plot's
            // width; the whole of it on hover.
            let fits = ((width - f.left - f.right) / 6.0).max(20.0) as usize;
            let shown: String = if self.flag.chars().count() > fits {
                self.flag.chars().take(fits - 1).chain(['…']).collect()
            } else {
                self.flag.clone()
            };
            let _ = write!(
                svg,
                r##"<text class="flagged" x="{}" y="32" font-size="11" fill="#b4300f"><title>{}</title>{}</text>"##,
                f.left,
                escape(&self.flag),
                escape(&shown)
            );
        }
    }

    /// Frame, ticks, grid and the axes' labels, around the plot's area
    /// `(x0, x1, y0, y1)`.
    fn write_frame(
        &self,
        svg: &mut String,
        x: &Axis,
        y: &Axis,
        (x0, x1, y0, y1): (f64, f64, f64, f64),
        plot_height: f64,
    ) {
        let _ = write!(
            svg,
            r##"<rect x="{x0}" y="{y1}" width="{}" height="{}" fill="none" stroke="#333"/>"##,
            x1 - x0,
            y0 - y1
        );
        for (v, label) in x.ticks() {
            if let Some(px) = x.map(v) {
                let _ = write!(
                    svg,
                    r##"<line x1="{px:.1}" y1="{y1}" x2="{px:.1}" y2="{y0}" stroke="#ddd"/><text x="{px:.1}" y="{}" text-anchor="middle">{}</text>"##,
                    y0 + 16.0,
                    tick_text(&label)
                );
            }
        }
        y_grid(svg, y, x0, x1);
        let _ = write!(
            svg,
            r##"<text x="{:.1}" y="{}" text-anchor="middle">{}</text>"##,
            (x0 + x1) / 2.0,
            plot_height - 14.0,
            rich(&self.x_label)
        );
        y_label(svg, &self.y_label, y0, y1);
    }
}

/// What is missing, in place of the data in the plot's area `(x0, x1, y0,
/// y1)`: wrapped to its width, a line per tspan.
fn write_missing(svg: &mut String, missing: &str, (x0, x1, y0, y1): (f64, f64, f64, f64)) {
    let per_line = (((x1 - x0) / 6.8) as usize).max(20);
    let lines = wrap(missing, per_line);
    let first = (y0 + y1) / 2.0 - 8.0 * (lines.len() as f64 - 1.0);
    let _ = write!(
        svg,
        r##"<text class="missing" x="{:.1}" y="{first:.1}" text-anchor="middle" fill="#888">"##,
        (x0 + x1) / 2.0,
    );
    for (k, line) in lines.iter().enumerate() {
        let _ = write!(
            svg,
            r##"<tspan x="{:.1}" dy="{}">{}</tspan>"##,
            (x0 + x1) / 2.0,
            if k == 0 { 0.0 } else { 16.0 },
            escape(line)
        );
    }
    svg.push_str("</text>");
}

impl Series {
    /// The series on axes `(x, y)`: its line, and its markers with their
    /// error bars (cut at the plot's edges `y0` and `y1`).
    fn write_data(
        &self,
        svg: &mut String,
        colour: &str,
        (x, y): (&Axis, &Axis),
        (y0, y1): (f64, f64),
    ) {
        let mapped: Vec<(f64, f64, Option<f64>, f64)> = self
            .points
            .iter()
            .filter_map(|&(px, py, e)| Some((x.map(px)?, y.map(py)?, e, py)))
            .collect();
        if self.connect || self.fit_line {
            let path: Vec<String> = mapped
                .iter()
                .map(|p| format!("{:.1},{:.1}", p.0, p.1))
                .collect();
            let dash = if self.fit_line {
                r#" stroke-dasharray="6 4""#
            } else {
                ""
            };
            let _ = write!(
                svg,
                r##"<polyline points="{}" fill="none" stroke="{colour}" stroke-width="1.5"{dash}/>"##,
                path.join(" ")
            );
        }
        if !self.fit_line {
            for &(px, py, e, raw) in &mapped {
                if let Some(e) = e.filter(|e| *e > 0.0) {
                    let lo = y.map(raw - e).unwrap_or(y0);
                    let hi = y.map(raw + e).unwrap_or(y1);
                    let _ = write!(
                        svg,
                        r##"<line x1="{px:.1}" y1="{lo:.1}" x2="{px:.1}" y2="{hi:.1}" stroke="{colour}"/>"##
                    );
                }
                let _ = write!(
                    svg,
                    r##"<circle class="point" cx="{px:.1}" cy="{py:.1}" r="3" fill="{colour}"/>"##
                );
            }
        }
    }

    /// The series' legend entry at `(lx, ly)`: its mark and its label.
    fn write_legend_entry(&self, svg: &mut String, colour: &str, lx: f64, ly: f64) {
        if self.fit_line {
            let _ = write!(
                svg,
                r##"<line x1="{lx}" y1="{ly}" x2="{}" y2="{ly}" stroke="{colour}" stroke-dasharray="6 4"/>"##,
                lx + 16.0
            );
        } else {
            let _ = write!(
                svg,
                r##"<circle cx="{}" cy="{ly}" r="4" fill="{colour}"/>"##,
                lx + 8.0
            );
        }
        let _ = write!(
            svg,
            r##"<text x="{}" y="{}">{}</text>"##,
            lx + 22.0,
            ly + 4.0,
            rich(&self.label)
        );
    }
}

/// One group of bars: a value (with its error, and whether it is a lower
/// bound) for each category, or none.
#[derive(Clone, Debug, Default)]
pub struct BarGroup {
    pub label: String,
    pub values: Vec<Option<Bar>>,
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Bar {
    pub value: f64,
    pub error: Option<f64>,
    pub bound: BarBound,
}

/// A bound is drawn hollow, with an arrow the way the true value lies.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BarBound {
    Value,
    Lower,
    Upper,
}

/// Bars by category, each category holding one bar per group, drawn from
/// `base` (1 for a ratio on a log axis: bars above it are larger).
#[derive(Clone, Debug, Default)]
pub struct BarChart {
    pub title: String,
    pub y_label: String,
    pub y_log: bool,
    pub base: f64,
    pub categories: Vec<String>,
    pub groups: Vec<BarGroup>,
    pub caption: String,
}

impl BarChart {
    pub fn render(&self) -> String {
        let (left, right, top, bottom) = (78.0, 200.0, 36.0, 150.0);
        let per = 14.0 * self.groups.len().max(1) as f64 + 12.0;
        let width = (left + right + per * self.categories.len() as f64).max(500.0);
        let height = 460.0;
        let mut ys = vec![self.base];
        for g in &self.groups {
            for b in g.values.iter().flatten() {
                let e = b.error.unwrap_or(0.0);
                ys.extend([b.value, b.value - e, b.value + e]);
            }
        }
        let ys: Vec<f64> = ys.into_iter().filter(|y| !self.y_log || *y > 0.0).collect();
        let (x0, x1, y0, y1) = (left, width - right, height - bottom, top);
        let y = Axis::new(&ys, self.y_log, y0, y1);
        let mut svg = String::new();
        let title = escape(&self.title);
        let _ = write!(
            svg,
            r##"<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {width} {height}" width="{width}" height="{height}" font-family="sans-serif" font-size="12" role="img" aria-label="{title}"><rect width="{width}" height="{height}" fill="#fff"/>"##
        );
        if !self.caption.is_empty() {
            let _ = write!(svg, "<desc>{}</desc>", escape(&self.caption));
        }
        let _ = write!(
            svg,
            r##"<text x="{left}" y="20" font-size="14" font-weight="bold">{title}</text><rect x="{x0}" y="{y1}" width="{}" height="{}" fill="none" stroke="#333"/>"##,
            x1 - x0,
            y0 - y1
        );
        y_grid(&mut svg, &y, x0, x1);
        y_label(&mut svg, &self.y_label, y0, y1);
        let base = y.map(self.base).unwrap_or(y0).clamp(y1, y0);
        let _ = write!(
            svg,
            r##"<line x1="{x0}" y1="{base:.1}" x2="{x1}" y2="{base:.1}" stroke="#333"/>"##
        );
        let slot = (x1 - x0) / self.categories.len().max(1) as f64;
        let bar = ((slot - 8.0) / self.groups.len().max(1) as f64).min(14.0);
        for (c, name) in self.categories.iter().enumerate() {
            let centre = x0 + slot * (c as f64 + 0.5);
            let _ = write!(
                svg,
                r##"<text transform="translate({centre:.1} {:.1}) rotate(-50)" text-anchor="end">{}</text>"##,
                y0 + 12.0,
                escape(name)
            );
            let start = centre - 0.5 * bar * self.groups.len() as f64;
            for (k, g) in self.groups.iter().enumerate() {
                let Some(b) = g.values.get(c).copied().flatten() else {
                    continue;
                };
                let Some(top) = y.map(b.value) else { continue };
                let colour = COLOURS[k % COLOURS.len()];
                let bx = start + bar * k as f64;
                let (lo, hi) = (top.min(base), top.max(base));
                let fill = if b.bound == BarBound::Value {
                    colour
                } else {
                    "none"
                };
                let _ = write!(
                    svg,
                    r##"<rect class="bar" x="{bx:.1}" y="{lo:.1}" width="{:.1}" height="{:.1}" fill="{fill}" stroke="{colour}"/>"##,
                    bar - 2.0,
                    (hi - lo).max(0.5)
                );
                let mid = bx + 0.5 * (bar - 2.0);
                if let Some(e) = b.error.filter(|e| *e > 0.0) {
                    let elo = y.map(b.value - e).unwrap_or(y0);
                    let ehi = y.map(b.value + e).unwrap_or(y1);
                    let _ = write!(
                        svg,
                        r##"<line x1="{mid:.1}" y1="{elo:.1}" x2="{mid:.1}" y2="{ehi:.1}" stroke="#000"/>"##
                    );
                }
                let arrow = match b.bound {
                    BarBound::Value => None,
                    BarBound::Lower => Some(("&#8593;", top - 4.0)),
                    BarBound::Upper => Some(("&#8595;", top + 14.0)),
                };
                if let Some((arrow, ay)) = arrow {
                    let _ = write!(
                        svg,
                        r##"<text x="{mid:.1}" y="{ay:.1}" text-anchor="middle" fill="{colour}">{arrow}</text>"##
                    );
                }
            }
        }
        for (k, g) in self.groups.iter().enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            let ly = top + 8.0 + ROW * k as f64;
            let _ = write!(
                svg,
                r##"<rect x="{}" y="{}" width="12" height="10" fill="{colour}"/><text x="{}" y="{}">{}</text>"##,
                x1 + 12.0,
                ly - 5.0,
                x1 + 30.0,
                ly + 4.0,
                escape(&g.label)
            );
        }
        let note_y = top + 8.0 + ROW * self.groups.len() as f64 + 4.0;
        let _ = write!(
            svg,
            r##"<text x="{}" y="{note_y}" fill="#555">hollow: a bound</text><text x="{}" y="{}" fill="#555">(&#8593; lower, &#8595; upper)</text>"##,
            x1 + 12.0,
            x1 + 12.0,
            note_y + ROW
        );
        svg.push_str("</svg>");
        svg
    }
}

#[cfg(test)]
mod label_tests {
    use super::*;

    #[test]
    fn names_become_symbols_and_marks_become_sub_and_superscripts() {
        let sub = |t: &str| format!(r#"<tspan baseline-shift="sub" font-size="75%">{t}</tspan>"#);
        let sup = |t: &str| format!(r#"<tspan baseline-shift="super" font-size="75%">{t}</tspan>"#);
        assert_eq!(rich("tau"), "τ");
        assert_eq!(rich("xi_d"), format!("ξ{}", sub("d")));
        assert_eq!(
            rich("v0^2 - vc^2"),
            format!("v{}{} − v{}{}", sub("0"), sup("2"), sub("c"), sup("2"))
        );
        assert_eq!(
            rich("chi4_peak / chi4_inf"),
            format!("χ{} / χ{}", sub("4,peak"), sub("4,∞"))
        );
        assert_eq!(rich("tau / tau_inf"), format!("τ / τ{}", sub("∞")));
        assert_eq!(rich("f + A t^-a"), format!("f + A t{}", sup("-a")));
        assert_eq!(rich("N_{cells}"), format!("N{}", sub("cells")));
        assert_eq!(rich("gamma_prime=0.71"), "γ'=0.71");
        // Only whole words: a word that contains a name stays as written.
        assert_eq!(rich("taus nuance p0s"), "taus nuance p0s");
        assert_eq!(rich("a<b_"), "a&lt;b_");
    }

    /// However many series and however long their labels, the legend sits
    /// below the plot inside the canvas, one label per slot.
    #[test]
    fn legends_stay_inside_the_canvas_below_the_plot() {
        for (count, chars) in [(1usize, 5usize), (9, 12), (30, 40), (4, 90)] {
            let plot = Plot {
                title: "t".into(),
                series: (0..count)
                    .map(|k| Series {
                        label: format!("{k:0>width$}", width = chars),
                        points: vec![(1.0, k as f64, None)],
                        ..Series::default()
                    })
                    .collect(),
                ..Plot::default()
            };
            let columns = plot.legend_columns(MAIN);
            let column = (MAIN.width - MAIN.left) / columns as f64;
            // A label's width at the legend's font (about 6.6 px a character).
            assert!(
                30.0 + 6.6 * chars as f64 <= column || columns == 1,
                "{count} x {chars}"
            );
            let rows = count.div_ceil(columns);
            assert_eq!(plot.height(MAIN), MAIN.height + ROW * rows as f64 + 12.0);
            let svg = plot.render();
            let height = plot.height(MAIN);
            for k in 0..count {
                let label = format!("{k:0>width$}", width = chars);
                let at = svg
                    .find(&format!(">{label}</text>"))
                    .expect("every label drawn");
                let tag = &svg[svg[..at].rfind("<text").unwrap()..at];
                let num = |name: &str| -> f64 {
                    let from = tag.find(&format!("{name}=\"")).unwrap() + name.len() + 2;
                    tag[from..].split('"').next().unwrap().parse().unwrap()
                };
                let (x, y) = (num("x"), num("y"));
                assert!(
                    y > MAIN.height - MAIN.bottom && y <= height,
                    "{count} x {chars}: row at {y}"
                );
                assert!(
                    (0.0..MAIN.width).contains(&x),
                    "{count} x {chars}: column at {x}"
                );
                if columns > 1 {
                    assert!(
                        x + 6.6 * chars as f64 <= MAIN.width + 1.0,
                        "{count} x {chars}: overflows at {x}"
                    );
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn linear_ticks_are_round_steps_covering_the_data() {
        let axis = Axis::new(&[0.0, 0.93], false, 0.0, 100.0);
        let ticks = axis.ticks();
        let values: Vec<f64> = ticks.iter().map(|t| t.0).collect();
        // A step of 0.1 or 0.2 over [0, 0.93] padded by 5%.
        assert!(values.len() >= 4 && values.len() <= 11, "{values:?}");
        assert!(values
            .windows(2)
            .all(|w| (w[1] - w[0] - (values[1] - values[0])).abs() < 1e-12));
        assert!(values[0] >= axis.lo && *values.last().unwrap() <= axis.hi + 1e-9);
        assert_eq!(ticks[0].1, "0.0");
        // Each tick maps inside the drawing range.
        for (v, _) in &ticks {
            let x = axis.map(*v).unwrap();
            assert!((0.0..=100.0).contains(&x), "{v} -> {x}");
        }
    }

    #[test]
    fn log_ticks_are_decades_or_their_multiples() {
        let wide = Axis::new(&[1e-2, 1e3], true, 0.0, 100.0).ticks();
        let labels: Vec<&str> = wide.iter().map(|t| t.1.as_str()).collect();
        assert_eq!(labels, ["0.01", "0.1", "1", "10", "100", "1000"]);
        // Up to four decades: 2 and 5 times the decades too, from the tick
        // below the data to the one above it.
        let narrow = Axis::new(&[1.5, 8.0], true, 0.0, 100.0).ticks();
        let values: Vec<f64> = narrow.iter().map(|t| t.0).collect();
        assert_eq!(values, [1.0, 2.0, 5.0, 10.0]);
        let n = Axis::new(&[64.0, 144.0], true, 0.0, 100.0).ticks();
        let labels: Vec<&str> = n.iter().map(|t| t.1.as_str()).collect();
        assert_eq!(labels, ["50", "100", "200"]);
        // Far from 1, labels are powers; a non-positive value is not drawn.
        assert_eq!(format_log_tick(1.0, 6), "10^6");
        assert_eq!(format_log_tick(2.0, -5), "2x10^-5");
        assert_eq!(Axis::new(&[1.0, 10.0], true, 0.0, 1.0).map(0.0), None);
    }

    /// Every point of a log axis of up to four decades lies between two
    /// labelled ticks at most a factor 2.5 apart, whatever the data.
    #[test]
    fn every_point_of_a_log_axis_lies_between_labels_at_most_2_5_apart() {
        let mut seed = 7u64;
        let mut uniform = move || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        for _ in 0..2000 {
            let first = 10f64.powf(-6.0 + 12.0 * uniform());
            let span = 10f64.powf(4.0 * uniform());
            let values: Vec<f64> = (0..5).map(|_| first * span.powf(uniform())).collect();
            let axis = Axis::new(&values, true, 0.0, 100.0);
            let ticks: Vec<f64> = axis.ticks().iter().map(|t| t.0).collect();
            for &v in &values {
                let below = ticks
                    .iter()
                    .copied()
                    .filter(|t| *t <= v * (1.0 + 1e-12))
                    .fold(0.0, f64::max);
                let above = ticks
                    .iter()
                    .copied()
                    .filter(|t| *t >= v * (1.0 - 1e-12))
                    .fold(f64::INFINITY, f64::min);
                assert!(
                    below > 0.0 && above.is_finite() && above / below <= 2.5 + 1e-9,
                    "{v} between {below} and {above}: {ticks:?} for {values:?}"
                );
                let x = axis.map(v).unwrap();
                assert!((0.0..=100.0).contains(&x), "{v} drawn outside the frame");
            }
        }
    }

    #[test]
    fn one_value_or_none_still_gives_an_axis() {
        let one = Axis::new(&[3.0], false, 0.0, 1.0);
        assert!(one.lo < 3.0 && one.hi > 3.0);
        let none = Axis::new(&[f64::NAN], false, 0.0, 1.0);
        assert!(none.lo < 0.0 && none.hi > 1.0);
        assert!(!none.ticks().is_empty());
    }

    #[test]
    fn tick_text_writes_exponents_as_superscripts_and_escapes() {
        assert_eq!(
            tick_text("10^-3"),
            r#"10<tspan dy="-5" font-size="9">-3</tspan>"#
        );
        assert_eq!(tick_text("a<b"), "a&lt;b");
    }
}

#[cfg(test)]
mod bar_tests {
    use super::*;

    /// A bar above the base rises from it, one below hangs from it; a
    /// lower bound is hollow; every category is labelled once.
    #[test]
    fn bars_stand_on_their_base() {
        let chart = BarChart {
            title: "t".into(),
            y_label: "ratio".into(),
            y_log: true,
            base: 1.0,
            categories: vec!["a".into(), "b".into()],
            groups: vec![BarGroup {
                label: "g".into(),
                values: vec![
                    Some(Bar {
                        value: 4.0,
                        error: Some(0.5),
                        bound: BarBound::Value,
                    }),
                    Some(Bar {
                        value: 0.25,
                        error: None,
                        bound: BarBound::Lower,
                    }),
                ],
            }],
            caption: String::new(),
        };
        let svg = chart.render();
        assert_eq!(svg.matches(r#"class="bar""#).count(), 2);
        assert_eq!(svg.matches(r##"fill="none" stroke="#0072B2""##).count(), 1);
        let ys: Vec<(f64, f64)> = svg
            .split(r#"class="bar""#)
            .skip(1)
            .map(|part| {
                let num = |key: &str| -> f64 {
                    let rest = &part[part.find(key).unwrap() + key.len()..];
                    rest[..rest.find('"').unwrap()].parse().unwrap()
                };
                (num(r#" y=""#), num(r#"height=""#))
            })
            .collect();
        // Equal heights on a log axis (4 and 1/4 are a factor 4 each way),
        // the first ending where the second begins.
        assert!((ys[0].1 - ys[1].1).abs() < 0.2, "{ys:?}");
        assert!((ys[0].0 + ys[0].1 - ys[1].0).abs() < 0.2, "{ys:?}");
    }
}
