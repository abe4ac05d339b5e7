//! The monolayer as SVG: each cell a polygon, coloured by its displacement
//! over the snapshot's lag (the mobile regions of dynamic heterogeneity) or
//! by its shape index; one panel per snapshot, periodic images drawn where
//! a cell crosses the edge of the box.

use std::fmt::Write;

use super::svg::escape;
use crate::sim::snapshot::Snapshot;

/// What the colour of a cell shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Colour {
    Displacement,
    ShapeIndex,
}

impl Colour {
    fn value(self, cell: &crate::sim::snapshot::SnapshotCell) -> Option<f64> {
        match self {
            Colour::Displacement => cell.displacement,
            Colour::ShapeIndex => Some(cell.shape_index),
        }
    }

    fn name(self) -> &'static str {
        match self {
            Colour::Displacement => "displacement over the lag",
            Colour::ShapeIndex => "shape index p / sqrt(a)",
        }
    }
}

/// One panel: a snapshot and what it is of.
pub struct Panel<'a> {
    pub label: String,
    pub snapshot: &'a Snapshot,
}

const SIDE: f64 = 300.0;
const GAP: f64 = 20.0;
const TOP: f64 = 40.0;
const BOTTOM: f64 = 76.0;
const MIN_WIDTH: f64 = 560.0;

/// Viridis at five stops, interpolated linearly.
fn colour_of(t: f64) -> String {
    const STOPS: [(f64, f64, f64); 5] = [
        (68.0, 1.0, 84.0),
        (59.0, 82.0, 139.0),
        (33.0, 145.0, 140.0),
        (94.0, 201.0, 98.0),
        (253.0, 231.0, 37.0),
    ];
    let t = if t.is_finite() {
        t.clamp(0.0, 1.0)
    } else {
        0.0
    };
    let x = t * (STOPS.len() - 1) as f64;
    let i = (x.floor() as usize).min(STOPS.len() - 2);
    let f = x - i as f64;
    let (a, b) = (STOPS[i], STOPS[i + 1]);
    let mix = |p: f64, q: f64| (p + f * (q - p)).round() as u8;
    format!(
        "#{:02x}{:02x}{:02x}",
        mix(a.0, b.0),
        mix(a.1, b.1),
        mix(a.2, b.2)
    )
}

/// The colour range of the values: from the smallest to the 98th
/// percentile, so one fast cell does not wash out the rest.
fn range(values: &[f64]) -> (f64, f64) {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return (0.0, 1.0);
    }
    v.sort_by(f64::total_cmp);
    let lo = v[0];
    let hi = v[((v.len() - 1) as f64 * 0.98).round() as usize];
    if hi > lo {
        (lo, hi)
    } else {
        (lo, lo + 1.0)
    }
}

/// The SVG of the panels; with none, a frame that says what is `missing`.
pub fn render(
    title: &str,
    caption: &str,
    panels: &[Panel],
    colour: Colour,
    missing: &str,
) -> String {
    let columns = panels.len().clamp(1, 3);
    let rows = panels.len().div_ceil(3).max(1);
    // Wide enough for the colour bar's caption with one panel.
    let width = (GAP + columns as f64 * (SIDE + GAP)).max(MIN_WIDTH);
    let height = TOP + rows as f64 * (SIDE + GAP + 18.0) + BOTTOM;
    let mut svg = String::new();
    let _ = write!(
        svg,
        r##"<svg xmlns="http://www.w3.org/2000/svg" viewBox="0 0 {width} {height}" width="{width}" height="{height}" font-family="sans-serif" font-size="12" role="img" aria-label="{t}"><title>{t}</title><desc>{c}</desc><rect width="{width}" height="{height}" fill="#fff"/><text x="{GAP}" y="22" font-size="14" font-weight="bold">{t}</text>"##,
        t = escape(title),
        c = escape(caption)
    );
    if panels.is_empty() {
        let _ = write!(
            svg,
            r##"<rect x="{GAP}" y="{TOP}" width="{SIDE}" height="{SIDE}" fill="none" stroke="#333"/><text class="missing" x="{:.1}" y="{:.1}" text-anchor="middle" fill="#888">{}</text></svg>"##,
            GAP + SIDE / 2.0,
            TOP + SIDE / 2.0,
            escape(missing)
        );
        return svg;
    }
    // One scale for every panel, so that a colour means one value
    // throughout and the panels can be compared.
    let values: Vec<Vec<f64>> = panels
        .iter()
        .map(|p| {
            p.snapshot
                .cells
                .iter()
                .map(|c| colour.value(c).unwrap_or(f64::NAN))
                .collect()
        })
        .collect();
    let (lo, hi) = range(&values.concat());
    for (k, (panel, values)) in panels.iter().zip(&values).enumerate() {
        write_panel(&mut svg, k, panel, values, (lo, hi));
    }
    write_colour_bar(&mut svg, height, (lo, hi), colour);
    svg
}

/// Panel `k`, its cells coloured by `values` on the scale `lo..hi`, in
/// its place of the grid of three columns.
fn write_panel(svg: &mut String, k: usize, panel: &Panel, values: &[f64], (lo, hi): (f64, f64)) {
    let (col, row) = ((k % 3) as f64, (k / 3) as f64);
    let x0 = GAP + col * (SIDE + GAP);
    let y0 = TOP + row * (SIDE + GAP + 18.0);
    let s = panel.snapshot;
    let scale = SIDE / s.box_length;
    let _ = write!(
        svg,
        r##"<clipPath id="box{k}"><rect x="{x0}" y="{y0}" width="{SIDE}" height="{SIDE}"/></clipPath><g clip-path="url(#box{k})" stroke="#333" stroke-width="0.4">"##
    );
    let l = s.box_length;
    for (cell, value) in s.cells.iter().zip(values) {
        let fill = colour_of((value - lo) / (hi - lo));
        let (min_x, max_x, min_y, max_y) = cell.polygon.iter().fold(
            (
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
            ),
            |(a, b, c, d), p| (a.min(p[0]), b.max(p[0]), c.min(p[1]), d.max(p[1])),
        );
        // The periodic images that reach into the box.
        for sx in [-l, 0.0, l] {
            for sy in [-l, 0.0, l] {
                if max_x + sx < 0.0 || min_x + sx > l || max_y + sy < 0.0 || min_y + sy > l {
                    continue;
                }
                let points: Vec<String> = cell
                    .polygon
                    .iter()
                    // y grows upwards in the box, downwards in SVG.
                    .map(|p| {
                        format!(
                            "{:.1},{:.1}",
                            x0 + (p[0] + sx) * scale,
                            y0 + SIDE - (p[1] + sy) * scale
                        )
                    })
                    .collect();
                let _ = write!(
                    svg,
                    r##"<polygon class="cell" points="{}" fill="{fill}"/>"##,
                    points.join(" ")
                );
            }
        }
    }
    let _ = write!(
        svg,
        r##"</g><rect x="{x0}" y="{y0}" width="{SIDE}" height="{SIDE}" fill="none" stroke="#333"/><text x="{x0}" y="{:.1}">{}</text>"##,
        y0 + SIDE + 14.0,
        escape(&panel.label)
    );
}

/// The colour bar below the panels of a figure `height` high, with the
/// values of the scale `lo..hi` at its ends and middle; and the closing
/// tag.
fn write_colour_bar(svg: &mut String, height: f64, (lo, hi): (f64, f64), colour: Colour) {
    let bar_y = height - BOTTOM + 16.0;
    const STEPS: usize = 50;
    const STEP_WIDTH: f64 = 4.0;
    for i in 0..STEPS {
        let _ = write!(
            svg,
            r##"<rect x="{:.1}" y="{bar_y}" width="4.2" height="10" fill="{}"/>"##,
            GAP + STEP_WIDTH * i as f64,
            colour_of(i as f64 / (STEPS - 1) as f64)
        );
    }
    let bar_width = STEP_WIDTH * STEPS as f64;
    for (f, anchor) in [(0.0, "start"), (0.5, "middle"), (1.0, "end")] {
        let _ = write!(
            svg,
            r##"<text class="tick" x="{:.1}" y="{:.1}" text-anchor="{anchor}">{}</text>"##,
            GAP + f * bar_width,
            bar_y + 24.0,
            tick(lo + f * (hi - lo))
        );
    }
    let _ = write!(
        svg,
        r##"<text x="{:.1}" y="{:.1}">{}</text><text x="{GAP}" y="{:.1}" fill="#555">one scale for every panel; the top 2% at the top colour</text></svg>"##,
        GAP + bar_width + 12.0,
        bar_y + 9.0,
        colour.name(),
        bar_y + 44.0
    );
}

/// A colour-bar value: to three decimals, in exponent form outside
/// [0.01, 10^4).
fn tick(x: f64) -> String {
    if x != 0.0 && (x.abs() >= 1e4 || x.abs() < 1e-2) {
        format!("{x:.2e}")
    } else {
        format!("{}", (x * 1e3).round() / 1e3)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_colour_scale_runs_from_dark_to_light_and_clamps() {
        assert_eq!(colour_of(0.0), "#440154");
        assert_eq!(colour_of(1.0), "#fde725");
        assert_eq!(colour_of(-3.0), colour_of(0.0));
        assert_eq!(colour_of(f64::NAN), colour_of(0.0));
        // The range ignores the top 2% and never collapses to a point.
        let mut v: Vec<f64> = (0..100).map(f64::from).collect();
        v.push(1e9);
        let (lo, hi) = range(&v);
        assert_eq!(lo, 0.0);
        assert!(hi < 100.0);
        assert_eq!(range(&[2.0, 2.0]), (2.0, 3.0));
    }

    fn square(displacement: f64) -> Snapshot {
        let cell = crate::sim::snapshot::SnapshotCell {
            polygon: vec![[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]],
            shape_index: 4.0,
            displacement: Some(displacement),
        };
        Snapshot {
            box_length: 2.0,
            lag: 1.0,
            cells: vec![cell],
        }
    }

    #[test]
    fn every_panel_shares_one_scale_and_the_bar_says_its_values() {
        let (slow, fast) = (square(0.5), square(2.5));
        let panel = |snapshot| Panel {
            label: String::new(),
            snapshot,
        };
        let svg = render(
            "t",
            "c",
            &[panel(&slow), panel(&fast)],
            Colour::Displacement,
            "",
        );
        // The slow panel's cell at the bottom of the shared scale, the fast
        // one's at the top: a panel scaled on its own would make both dark.
        let fills: Vec<&str> = svg
            .split(r#"<polygon class="cell""#)
            .skip(1)
            .map(|p| {
                p.split("fill=\"")
                    .nth(1)
                    .unwrap()
                    .split('"')
                    .next()
                    .unwrap()
            })
            .collect();
        // Each cell's square and its three images across the box's edges.
        assert_eq!(fills.len(), 8, "{svg}");
        assert!(fills[..4].iter().all(|f| *f == "#440154"), "{fills:?}");
        assert!(fills[4..].iter().all(|f| *f == "#fde725"), "{fills:?}");
        for value in ["0.5", "1.5", "2.5"] {
            assert!(svg.contains(&format!(">{value}</text>")), "{value}: {svg}");
        }
        assert_eq!(tick(0.001234), "1.23e-3");
        assert_eq!(tick(12.3456), "12.346");
    }
}
