//! PNG plots of a replay (plotters, bitmap backend). They carry no text, so no font is needed on
//! the machine; report.json's `plots` key says what each axis and colour means.

use std::path::Path;

use anyhow::Context;
use plotters::prelude::*;
use slipmap_pipeline::Pipeline;

use crate::cmd::replay::ReplayRun;

const PALETTE: [RGBColor; 8] = [
    RGBColor(230, 25, 75),
    RGBColor(60, 180, 75),
    RGBColor(0, 130, 200),
    RGBColor(245, 130, 48),
    RGBColor(145, 30, 180),
    RGBColor(70, 240, 240),
    RGBColor(240, 50, 230),
    RGBColor(128, 128, 0),
];

fn colour(k: usize) -> RGBColor {
    PALETTE[k % PALETTE.len()]
}

/// Writes slip_curves.png, costmap.png, clusters.png and reliability.png into `out`.
pub fn write_all(out: &Path, pipeline: &Pipeline, run: &ReplayRun) -> anyhow::Result<()> {
    slip_curves(&out.join("slip_curves.png"), pipeline, run).context("slip_curves.png")?;
    costmap(&out.join("costmap.png"), pipeline, run).context("costmap.png")?;
    clusters(&out.join("clusters.png"), pipeline).context("clusters.png")?;
    reliability(&out.join("reliability.png"), pipeline).context("reliability.png")?;
    Ok(())
}

/// Reliability diagram of the slip intervals on the rover's traversals: nominal coverage (x,
/// 0..100 %) against the share of traversals the calibrated interval then held (y), with the
/// diagonal a calibrated interval lies on.
fn reliability(path: &Path, pipeline: &Pipeline) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (500, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut c = ChartBuilder::on(&root)
        .margin(15)
        .build_cartesian_2d(0f64..100f64, 0f64..100f64)?;
    c.draw_series(std::iter::once(PathElement::new(
        vec![(0.0, 0.0), (100.0, 100.0)],
        BLACK.mix(0.4),
    )))?;
    for v in [50.0, 80.0, 90.0, 95.0] {
        c.draw_series(std::iter::once(PathElement::new(
            vec![(v, 0.0), (v, 100.0)],
            BLACK.mix(0.1),
        )))?;
    }
    let levels = slipmap_pipeline::calibration::RELIABILITY_LEVELS;
    if let Some(obs) = pipeline.calibration().reliability_pct() {
        let pts: Vec<(f64, f64)> = levels.iter().map(|n| 100.0 * n).zip(obs).collect();
        c.draw_series(std::iter::once(PathElement::new(
            pts.clone(),
            colour(2).stroke_width(3),
        )))?;
        c.draw_series(pts.iter().map(|p| Circle::new(*p, 5, colour(0).filled())))?;
    }
    root.present()?;
    Ok(())
}

fn learnt_class(pipeline: &Pipeline, f: &[f64], slope_deg: f64) -> Option<usize> {
    pipeline
        .model()
        .and_then(|m| m.predict(f, slope_deg).ok())
        .map(|p| p.class)
}

fn slip_curves(path: &Path, pipeline: &Pipeline, run: &ReplayRun) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (1200, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let (l, r) = root.split_horizontally(600);
    let samples = pipeline.samples();
    // left: learnt
    {
        let mut c = ChartBuilder::on(&l)
            .margin(15)
            .build_cartesian_2d(-20f64..20f64, -20f64..100f64)?;
        c.draw_series(std::iter::once(PathElement::new(
            vec![(-20.0, 0.0), (20.0, 0.0)],
            BLACK.mix(0.3),
        )))?;
        c.draw_series(std::iter::once(PathElement::new(
            vec![(0.0, -20.0), (0.0, 100.0)],
            BLACK.mix(0.3),
        )))?;
        c.draw_series(samples.iter().map(|s| {
            let k = learnt_class(pipeline, &s.features, s.slope_deg).unwrap_or(7);
            Circle::new((s.slope_deg, s.slip_pct), 3, colour(k).filled())
        }))?;
        if let Some(m) = pipeline.model() {
            for j in 0..m.n_classes() {
                let pts: Vec<(f64, f64)> = (-200..=200)
                    .map(|i| f64::from(i) * 0.1)
                    .map(|y| (y, m.slip_curve_pct(j, y)))
                    .collect();
                c.draw_series(std::iter::once(PathElement::new(
                    pts,
                    colour(j).stroke_width(3),
                )))?;
            }
        }
    }
    // right: truth
    {
        let mut c = ChartBuilder::on(&r)
            .margin(15)
            .build_cartesian_2d(-20f64..20f64, -20f64..100f64)?;
        c.draw_series(std::iter::once(PathElement::new(
            vec![(-20.0, 0.0), (20.0, 0.0)],
            BLACK.mix(0.3),
        )))?;
        c.draw_series(std::iter::once(PathElement::new(
            vec![(0.0, -20.0), (0.0, 100.0)],
            BLACK.mix(0.3),
        )))?;
        let mut pts = Vec::new();
        for s in &run.samples {
            if let Some(t) = crate::cmd::replay::truth_of(s, run) {
                pts.push((s.slope_deg, s.slip_pct, t.class));
            }
        }
        c.draw_series(
            pts.iter()
                .map(|(x, y, k)| Circle::new((*x, *y), 3, colour(*k).filled())),
        )?;
        if let Some(tc) = &run.truth_curves {
            for curve in &tc.curves {
                let p: Vec<(f64, f64)> = curve
                    .slope_deg
                    .iter()
                    .copied()
                    .zip(curve.slip_pct.iter().copied())
                    // inside the axes only: a clipped path is drawn along the border
                    .filter(|(x, y)| (-20.0..=20.0).contains(x) && (-20.0..=100.0).contains(y))
                    .collect();
                c.draw_series(std::iter::once(PathElement::new(
                    p,
                    colour(usize::from(curve.class_id)).stroke_width(3),
                )))?;
            }
        }
    }
    root.present()?;
    Ok(())
}

fn grey(v: f64) -> RGBColor {
    let g = (v.clamp(0.0, 100.0) * 2.55).round() as u8;
    RGBColor(g, g, g)
}

/// True slip-curve value (%) of a terrain at a slope, by linear interpolation of the truth curve.
fn truth_slip(run: &ReplayRun, class: usize, slope_deg: f64) -> Option<f64> {
    let tc = run.truth_curves.as_ref()?;
    let c = tc
        .curves
        .iter()
        .find(|c| usize::from(c.class_id) == class)?;
    let (x, y) = (&c.slope_deg, &c.slip_pct);
    if x.is_empty() {
        return None;
    }
    let i = x.partition_point(|v| *v < slope_deg);
    if i == 0 {
        return y.first().copied();
    }
    if i >= x.len() {
        return y.last().copied();
    }
    let t = (slope_deg - x[i - 1]) / (x[i] - x[i - 1]).max(1e-9);
    Some(y[i - 1] + t * (y[i] - y[i - 1]))
}

fn costmap(path: &Path, pipeline: &Pipeline, run: &ReplayRun) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (1000, 500)).into_drawing_area();
    root.fill(&WHITE)?;
    let Some(win) = pipeline.window() else {
        root.present()?;
        return Ok(());
    };
    let (l, r) = root.split_horizontally(500);
    let n = win.side_cells() as i32;
    let first = win.first_cell();
    let cell_px = (480 / n.max(1)).max(1);
    let unknown = RGBColor(40, 60, 160);
    let preds: std::collections::BTreeMap<_, _> = pipeline
        .cells()
        .filter_map(|(k, v)| v.prediction.map(|p| (*k, p.slip_pct)))
        .collect();
    for dx in 0..n {
        for dy in 0..n {
            let idx = slipmap_geometry::grid::CellIdx::new(first.ix + dx, first.iy + dy);
            let c = preds.get(&idx).map(|v| grey(*v)).unwrap_or(unknown);
            let (x0, y0) = (10 + dx * cell_px, 10 + (n - 1 - dy) * cell_px);
            l.draw(&Rectangle::new(
                [(x0, y0), (x0 + cell_px, y0 + cell_px)],
                c.filled(),
            ))?;
        }
    }
    // truth grid (grid_map layout: index (0,0) at max x, max y; column-major)
    if let Some(g) = &run.truth_grid {
        let rows = (g.info.length_x / g.info.resolution).round() as i64;
        let cols = (g.info.length_y / g.info.resolution).round() as i64;
        let x_min = g.info.pose.position.x - g.info.length_x / 2.0;
        let y_min = g.info.pose.position.y - g.info.length_y / 2.0;
        let li = |name: &str| g.layers.iter().position(|s| s == name);
        if let (Some(ci), Some(si)) = (li("terrain_class"), li("slope_deg")) {
            for dx in 0..n {
                for dy in 0..n {
                    let idx = slipmap_geometry::grid::CellIdx::new(first.ix + dx, first.iy + dy);
                    let cx = (f64::from(idx.ix) + 0.5) * win.cell_m;
                    let cy = (f64::from(idx.iy) + 0.5) * win.cell_m;
                    let i = ((cx - x_min) / g.info.resolution).floor() as i64;
                    let j = ((cy - y_min) / g.info.resolution).floor() as i64;
                    let col = if (0..rows).contains(&i) && (0..cols).contains(&j) {
                        let row = rows - 1 - i;
                        let column = cols - 1 - j;
                        let k = (column * rows + row) as usize;
                        let class = g.data[ci].data.get(k).copied().unwrap_or(f32::NAN);
                        let slope = g.data[si].data.get(k).copied().unwrap_or(f32::NAN);
                        if class.is_finite() && slope.is_finite() {
                            truth_slip(run, class.round().max(0.0) as usize, f64::from(slope))
                                .map(grey)
                                .unwrap_or(unknown)
                        } else {
                            unknown
                        }
                    } else {
                        unknown
                    };
                    let (x0, y0) = (10 + dx * cell_px, 10 + (n - 1 - dy) * cell_px);
                    r.draw(&Rectangle::new(
                        [(x0, y0), (x0 + cell_px, y0 + cell_px)],
                        col.filled(),
                    ))?;
                }
            }
        }
    }
    root.present()?;
    Ok(())
}

fn clusters(path: &Path, pipeline: &Pipeline) -> anyhow::Result<()> {
    let root = BitMapBackend::new(path, (600, 600)).into_drawing_area();
    root.fill(&WHITE)?;
    let samples = pipeline.samples();
    let pts: Vec<(f64, f64, usize)> = samples
        .iter()
        .filter(|s| s.features.len() >= 2)
        .map(|s| {
            (
                s.features[0],
                s.features[1],
                learnt_class(pipeline, &s.features, s.slope_deg).unwrap_or(7),
            )
        })
        .collect();
    if pts.is_empty() {
        root.present()?;
        return Ok(());
    }
    let (mut x0, mut x1, mut y0, mut y1) = (
        f64::INFINITY,
        f64::NEG_INFINITY,
        f64::INFINITY,
        f64::NEG_INFINITY,
    );
    for (x, y, _) in &pts {
        x0 = x0.min(*x);
        x1 = x1.max(*x);
        y0 = y0.min(*y);
        y1 = y1.max(*y);
    }
    let (px, py) = (((x1 - x0) * 0.05).max(1e-3), ((y1 - y0) * 0.05).max(1e-3));
    let mut c = ChartBuilder::on(&root)
        .margin(15)
        .build_cartesian_2d((x0 - px)..(x1 + px), (y0 - py)..(y1 + py))?;
    c.draw_series(
        pts.iter()
            .map(|(x, y, k)| Circle::new((*x, *y), 3, colour(*k).filled())),
    )?;
    if let Some(m) = pipeline.model() {
        for (j, cl) in m.classes().iter().enumerate() {
            if cl.mean.len() >= 2 {
                c.draw_series(std::iter::once(Cross::new(
                    (cl.mean[0], cl.mean[1]),
                    10,
                    colour(j).stroke_width(3),
                )))?;
            }
        }
    }
    root.present()?;
    Ok(())
}
