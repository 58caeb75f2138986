//! drive.png: the three planners' true paths over the world's terrain map (a colour per
//! terrain, darker where steeper), goals numbered in order. Text (axes, legend labels) is drawn
//! when a DejaVu Sans font is found on the machine; the colour key is also in drive.json `plot`.

use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;
use plotters::style::FontStyle;
use slipmap_drive::PlanGrid;
use slipmap_sim::{World, CELL_M};

/// The colour key of drive.png (drive.json `plot`).
pub const LEGEND: &str = "drive.png: x, y world frame (m). Background: terrain class (one light \
colour per terrain), darker where steeper, near-black above 20 deg. Paths: terrain_blind black, \
slipmap blue, oracle orange. Goals: red discs in order (numbered when a font is available); \
start: white disc.";

const BLIND: RGBColor = RGBColor(0, 0, 0);
const SLIPMAP: RGBColor = RGBColor(20, 70, 255);
const ORACLE: RGBColor = RGBColor(255, 140, 0);
const TERRAIN: [RGBColor; 6] = [
    RGBColor(200, 230, 170),
    RGBColor(240, 210, 160),
    RGBColor(190, 210, 240),
    RGBColor(230, 190, 220),
    RGBColor(220, 220, 150),
    RGBColor(180, 230, 225),
];
const FONT_PATHS: [&str; 3] = [
    "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/dejavu/DejaVuSans.ttf",
    "/usr/share/fonts/TTF/DejaVuSans.ttf",
];

/// Registers a sans-serif font for plotters once; false when none is on the machine.
fn font_available() -> bool {
    static FONT: OnceLock<bool> = OnceLock::new();
    *FONT.get_or_init(|| {
        for p in FONT_PATHS {
            if let Ok(bytes) = std::fs::read(p) {
                // Registered fonts live for the whole process (plotters wants 'static bytes).
                let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
                if plotters::style::register_font("sans-serif", FontStyle::Normal, bytes).is_ok() {
                    return true;
                }
            }
        }
        false
    })
}

fn shade(c: RGBColor, slope_deg: f64) -> RGBColor {
    if slope_deg > 20.0 {
        return RGBColor(40, 40, 40);
    }
    let f = 1.0 - 0.45 * (slope_deg / 20.0).clamp(0.0, 1.0);
    RGBColor(
        (f64::from(c.0) * f) as u8,
        (f64::from(c.1) * f) as u8,
        (f64::from(c.2) * f) as u8,
    )
}

/// Draws drive.png; `paths` are terrain_blind, slipmap, oracle.
pub fn draw(
    path: &Path,
    world: &World,
    grid: &PlanGrid,
    goals: &[[f64; 2]],
    start: [f64; 2],
    paths: [&Vec<[f64; 2]>; 3],
) -> anyhow::Result<()> {
    let text = font_available();
    let x0 = f64::from(grid.ix0()) * CELL_M;
    let y0 = f64::from(grid.iy0()) * CELL_M;
    let (x1, y1) = (
        x0 + grid.nx() as f64 * CELL_M,
        y0 + grid.ny() as f64 * CELL_M,
    );
    let px_per_cell = (800 / grid.nx().max(1)).clamp(2, 12) as u32;
    let side = (
        px_per_cell * grid.nx() as u32 + 120,
        px_per_cell * grid.ny() as u32 + 80,
    );
    let root = BitMapBackend::new(path, side).into_drawing_area();
    root.fill(&WHITE)?;
    let mut builder = ChartBuilder::on(&root);
    builder.margin(15);
    if text {
        builder
            .caption(
                format!("{}: paths to {} goals", world.config.name, goals.len()),
                ("sans-serif", 18),
            )
            .x_label_area_size(35)
            .y_label_area_size(45);
    }
    let mut c = builder.build_cartesian_2d(x0..x1, y0..y1)?;
    if text {
        c.configure_mesh()
            .disable_mesh()
            .x_desc("x (m)")
            .y_desc("y (m)")
            .label_style(("sans-serif", 13))
            .draw()?;
    }
    c.draw_series((0..grid.len()).map(|k| {
        let ctr = grid.centre_m(k);
        let class = usize::from(grid.truth.class_id[k]);
        let colour = shade(TERRAIN[class % TERRAIN.len()], grid.slope_deg(k));
        let h = 0.5 * CELL_M;
        Rectangle::new(
            [(ctr[0] - h, ctr[1] - h), (ctr[0] + h, ctr[1] + h)],
            colour.filled(),
        )
    }))?;
    for (p, colour, width) in [
        (paths[0], BLIND, 2),
        (paths[2], ORACLE, 3),
        (paths[1], SLIPMAP, 2),
    ] {
        let pts: Vec<(f64, f64)> = p.iter().map(|q| (q[0], q[1])).collect();
        let s = c.draw_series(std::iter::once(PathElement::new(
            pts,
            colour.stroke_width(width),
        )))?;
        if text {
            let name = match colour {
                BLIND => "terrain_blind",
                ORACLE => "oracle",
                _ => "slipmap",
            };
            s.label(name).legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(3))
            });
        }
    }
    c.draw_series(std::iter::once(Circle::new(
        (start[0], start[1]),
        6,
        WHITE.filled(),
    )))?;
    c.draw_series(
        goals
            .iter()
            .map(|g| Circle::new((g[0], g[1]), 7, RED.filled())),
    )?;
    if text {
        c.draw_series(goals.iter().enumerate().map(|(k, g)| {
            Text::new(
                format!("{}", k + 1),
                (g[0] + 0.6, g[1] + 0.6),
                ("sans-serif", 16),
            )
        }))?;
        for (k, t) in world.terrains.iter().enumerate() {
            let colour = TERRAIN[k % TERRAIN.len()];
            c.draw_series(std::iter::once(Rectangle::new(
                [(x0, y0), (x0, y0)],
                colour.filled(),
            )))?
            .label(t.name.clone())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], colour.filled()));
        }
        c.configure_series_labels()
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .label_font(("sans-serif", 13))
            .draw()?;
    } else {
        // Swatches only: terrain_blind, slipmap, oracle from the top left.
        for (k, colour) in [BLIND, SLIPMAP, ORACLE].into_iter().enumerate() {
            let y = y1 - 1.0 - 1.2 * k as f64;
            c.draw_series(std::iter::once(PathElement::new(
                vec![(x0 + 0.5, y), (x0 + 3.0, y)],
                colour.stroke_width(4),
            )))?;
        }
    }
    root.present()?;
    Ok(())
}
