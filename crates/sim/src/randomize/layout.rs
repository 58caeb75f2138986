//! Layout of randomized worlds: the looped path, the terrain patches (a jittered Voronoi mosaic
//! of cells a few metres across, assigned so that the path crosses every terrain several times),
//! and the heightmap (real DEM crop or synthetic hills) scaled so that the steepest slope along
//! the path is the drawn one.

use std::f64::consts::TAU;
use std::path::Path;

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::config::{DemConfig, HeightmapConfig, HillConfig};
use crate::error::{Result, SimError};
use crate::rover::{turn_angle_deg, wrap_angle};
use crate::terrain::Heightmap;

/// Half the side of the square world (m); the world is [-22, 22] m in x and y.
pub const HALF_SIZE_M: f64 = 22.0;
/// Farthest waypoint from the world centre (m).
pub const MAX_PATH_RADIUS_M: f64 = 13.5;
/// The real DEM, relative to the data folder.
pub const DEM: &str = "dem/jacksboro_fault_dem.png";

fn round(v: f64, digits: i32) -> f64 {
    let f = 10f64.powi(digits);
    (v * f).round() / f
}

/// A drawn loop: waypoints and the corner angle above which the rover turns in place.
#[derive(Debug, Clone)]
pub struct PathDraw {
    /// Waypoints (m), a closed loop around the world centre.
    pub waypoints: Vec<[f64; 2]>,
    /// Corners sharper than this (deg) are turned in place; at least two per lap.
    pub turn_in_place_deg: f64,
}

/// Turn angle (deg) at every waypoint of a closed loop.
pub fn corner_angles_deg(w: &[[f64; 2]]) -> Vec<f64> {
    let n = w.len();
    (0..n)
        .map(|k| turn_angle_deg(w[(k + n - 1) % n], w[k], w[(k + 1) % n]))
        .collect()
}

/// A star-shaped loop of 7-11 waypoints at 5-13.5 m from the centre (every other one pulled
/// in on "star" loops, which makes sharp corners), in either direction.
pub fn draw_path(rng: &mut ChaCha8Rng) -> PathDraw {
    let mut waypoints = Vec::new();
    for _ in 0..200 {
        let n = rng.gen_range(7..=11usize);
        let phase = rng.gen_range(0.0..TAU);
        let dir = if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
        let star = rng.gen_bool(0.4);
        waypoints = (0..n)
            .map(|k| {
                let a = phase + dir * (k as f64 + rng.gen_range(-0.3..0.3)) * TAU / n as f64;
                let r = match (star, k % 2) {
                    (true, 0) => rng.gen_range(10.0..MAX_PATH_RADIUS_M),
                    (true, _) => rng.gen_range(5.0..8.0),
                    _ => rng.gen_range(6.0..MAX_PATH_RADIUS_M),
                };
                [round(r * a.cos(), 2), round(r * a.sin(), 2)]
            })
            .collect();
        let shortest = (0..n)
            .map(|k| {
                let (a, b) = (waypoints[k], waypoints[(k + 1) % n]);
                ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt()
            })
            .fold(f64::INFINITY, f64::min);
        if shortest >= 3.0 {
            break;
        }
    }
    let mut corners = corner_angles_deg(&waypoints);
    corners.sort_by(|a, b| b.total_cmp(a));
    let mut t = rng.gen_range(40.0..70.0);
    if corners.len() >= 2 && corners[1] <= t {
        t = (corners[1] - 2.0).max(25.0);
    }
    PathDraw {
        waypoints,
        turn_in_place_deg: round(t, 1),
    }
}

/// Length (m) of a closed loop.
pub fn loop_length_m(w: &[[f64; 2]]) -> f64 {
    let n = w.len();
    (0..n)
        .map(|k| {
            let (a, b) = (w[k], w[(k + 1) % n]);
            ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt()
        })
        .sum()
}

/// Points every `step_m` along one lap of a closed loop, with the heading (rad) there.
pub fn loop_samples(w: &[[f64; 2]], step_m: f64) -> Vec<([f64; 2], f64)> {
    let n = w.len();
    let mut out = Vec::new();
    for k in 0..n {
        let (a, b) = (w[k], w[(k + 1) % n]);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len = (dx * dx + dy * dy).sqrt();
        let heading = dy.atan2(dx);
        let m = (len / step_m).ceil().max(1.0) as usize;
        for i in 0..m {
            let f = i as f64 / m as f64;
            out.push(([a[0] + dx * f, a[1] + dy * f], heading));
        }
    }
    out
}

/// The terrain patches: Voronoi cells of jittered grid sites, each with a terrain.
#[derive(Debug, Clone)]
pub struct Mosaic {
    /// Site positions (m).
    pub sites: Vec<[f64; 2]>,
    /// Grid index of each site.
    pub grid: Vec<(i64, i64)>,
    /// Voronoi cell of each site clipped to the world (empty for sites whose cell lies outside).
    pub polygons: Vec<Vec<[f64; 2]>>,
    /// Terrain index of each site.
    pub terrain: Vec<usize>,
    /// Grid spacing of the sites (m).
    pub spacing_m: f64,
}

/// Sutherland-Hodgman: the part of a convex polygon where n . p <= c.
fn clip(poly: &[[f64; 2]], n: [f64; 2], c: f64) -> Vec<[f64; 2]> {
    let mut out = Vec::with_capacity(poly.len() + 1);
    for i in 0..poly.len() {
        let a = poly[i];
        let b = poly[(i + 1) % poly.len()];
        let da = n[0] * a[0] + n[1] * a[1] - c;
        let db = n[0] * b[0] + n[1] * b[1] - c;
        if da <= 0.0 {
            out.push(a);
        }
        if (da < 0.0 && db > 0.0) || (da > 0.0 && db < 0.0) {
            let t = da / (da - db);
            out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
        }
    }
    out
}

impl Mosaic {
    fn nearest(&self, p: [f64; 2]) -> usize {
        let mut best = (f64::INFINITY, 0);
        for (k, s) in self.sites.iter().enumerate() {
            let d = (s[0] - p[0]).powi(2) + (s[1] - p[1]).powi(2);
            if d < best.0 {
                best = (d, k);
            }
        }
        best.1
    }

    /// Terrain under a point (nearest site; the rendered map adds edge noise).
    pub fn terrain_at(&self, p: [f64; 2]) -> usize {
        self.terrain[self.nearest(p)]
    }

    /// Per terrain: how many times the loop crosses it for at least `min_run_m`.
    pub fn crossings(
        &self,
        samples: &[([f64; 2], f64)],
        step_m: f64,
        k: usize,
        min_run_m: f64,
    ) -> Vec<usize> {
        let seq: Vec<usize> = samples.iter().map(|(p, _)| self.terrain_at(*p)).collect();
        let mut counts = vec![0; k];
        if seq.is_empty() {
            return counts;
        }
        // Start at a terrain change so the cyclic run over the lap's end is counted once.
        let start = (0..seq.len())
            .find(|&i| seq[i] != seq[(i + seq.len() - 1) % seq.len()])
            .unwrap_or(0);
        let mut run = 0usize;
        for j in 0..seq.len() {
            let i = (start + j) % seq.len();
            run += 1;
            let next = seq[(i + 1) % seq.len()];
            if next != seq[i] || j + 1 == seq.len() {
                if run as f64 * step_m >= min_run_m {
                    counts[seq[i]] += 1;
                }
                run = 0;
            }
        }
        counts
    }
}

/// Sites on a jittered grid of `spacing_m` over the world (and one spacing beyond), with their
/// Voronoi cells clipped to the world square.
fn voronoi(rng: &mut ChaCha8Rng, spacing_m: f64) -> Mosaic {
    let s = spacing_m;
    let lo = -HALF_SIZE_M - s;
    let n = ((2.0 * HALF_SIZE_M + 2.0 * s) / s).ceil() as i64;
    let mut sites = Vec::new();
    let mut grid = Vec::new();
    for gy in 0..n {
        for gx in 0..n {
            sites.push([
                lo + (gx as f64 + 0.5 + rng.gen_range(-0.35..0.35)) * s,
                lo + (gy as f64 + 0.5 + rng.gen_range(-0.35..0.35)) * s,
            ]);
            grid.push((gx, gy));
        }
    }
    let h = HALF_SIZE_M;
    let square = vec![[-h, -h], [h, -h], [h, h], [-h, h]];
    let polygons = (0..sites.len())
        .map(|i| {
            let mut poly = square.clone();
            let (gx, gy) = grid[i];
            for dy in -3..=3i64 {
                for dx in -3..=3i64 {
                    let (jx, jy) = (gx + dx, gy + dy);
                    if (dx, dy) == (0, 0) || jx < 0 || jy < 0 || jx >= n || jy >= n {
                        continue;
                    }
                    let j = (jy * n + jx) as usize;
                    let (a, b) = (sites[i], sites[j]);
                    let nrm = [b[0] - a[0], b[1] - a[1]];
                    let m = [0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1])];
                    poly = clip(&poly, nrm, nrm[0] * m[0] + nrm[1] * m[1]);
                    if poly.len() < 3 {
                        return Vec::new();
                    }
                }
            }
            let mut out: Vec<[f64; 2]> = Vec::with_capacity(poly.len());
            for p in &poly {
                let q = [round(p[0], 3), round(p[1], 3)];
                if out.last() != Some(&q) {
                    out.push(q);
                }
            }
            while out.len() > 1 && out.first() == out.last() {
                out.pop();
            }
            if out.len() < 3 {
                Vec::new()
            } else {
                out
            }
        })
        .collect();
    Mosaic {
        terrain: vec![0; sites.len()],
        sites,
        grid,
        polygons,
        spacing_m,
    }
}

/// Assigns terrains: the cells the loop visits first, in driving order, each to the terrain
/// crossed least so far that differs from the cells before and after it and from its
/// neighbours where possible; then the other cells, each unlike most of its neighbours.
fn assign(rng: &mut ChaCha8Rng, m: &mut Mosaic, samples: &[([f64; 2], f64)], k: usize) {
    let n_sites = m.sites.len();
    let mut visited: Vec<usize> = Vec::new();
    for (p, _) in samples {
        let c = m.nearest(*p);
        if visited.last() != Some(&c) {
            visited.push(c);
        }
    }
    while visited.len() > 1 && visited.first() == visited.last() {
        visited.pop();
    }
    let neighbours = |m: &Mosaic, i: usize| -> Vec<usize> {
        let (gx, gy) = m.grid[i];
        (0..n_sites)
            .filter(|&j| j != i && (m.grid[j].0 - gx).abs() <= 1 && (m.grid[j].1 - gy).abs() <= 1)
            .collect()
    };
    let mut assigned: Vec<Option<usize>> = vec![None; n_sites];
    let mut counts = vec![0usize; k];
    let nv = visited.len();
    for idx in 0..nv {
        let c = visited[idx];
        if let Some(t) = assigned[c] {
            counts[t] += 1;
            continue;
        }
        let prev = assigned[visited[(idx + nv - 1) % nv]];
        let next = assigned[visited[(idx + 1) % nv]];
        let nb: Vec<usize> = neighbours(m, c)
            .into_iter()
            .filter_map(|j| assigned[j])
            .collect();
        let mut cand: Vec<usize> = (0..k)
            .filter(|t| Some(*t) != prev && Some(*t) != next && !nb.contains(t))
            .collect();
        if cand.is_empty() {
            cand = (0..k)
                .filter(|t| Some(*t) != prev && Some(*t) != next)
                .collect();
        }
        if cand.is_empty() {
            cand = (0..k).collect();
        }
        let least = cand.iter().map(|t| counts[*t]).min().unwrap_or(0);
        cand.retain(|t| counts[*t] == least);
        let t = cand[rng.gen_range(0..cand.len())];
        assigned[c] = Some(t);
        counts[t] += 1;
    }
    for i in 0..n_sites {
        if assigned[i].is_some() {
            continue;
        }
        let nb: Vec<usize> = neighbours(m, i)
            .into_iter()
            .filter_map(|j| assigned[j])
            .collect();
        let clash = |t: usize| nb.iter().filter(|x| **x == t).count();
        let least = (0..k).map(clash).min().unwrap_or(0);
        let cand: Vec<usize> = (0..k).filter(|t| clash(*t) == least).collect();
        assigned[i] = Some(cand[rng.gen_range(0..cand.len())]);
    }
    m.terrain = assigned.into_iter().map(|t| t.unwrap_or(0)).collect();
}

/// Step (m) of the loop samples used for layout checks.
pub const SAMPLE_STEP_M: f64 = 0.2;
/// A crossing counts when the loop stays on the terrain for at least this (m).
pub const MIN_CROSSING_M: f64 = 1.2;
/// Least crossings of every terrain per lap that the mosaic draw aims for.
pub const MIN_CROSSINGS: usize = 3;

/// Draws the mosaic (cells 2.5-4.5 m across) for `k` terrains and a loop; redraws (smaller
/// cells after 20 tries) until the loop crosses every terrain at least 3 times per lap.
pub fn draw_mosaic(rng: &mut ChaCha8Rng, k: usize, waypoints: &[[f64; 2]]) -> Mosaic {
    let samples = loop_samples(waypoints, SAMPLE_STEP_M);
    let mut spacing = round(rng.gen_range(2.5..4.5), 2);
    let mut best: Option<(usize, Mosaic)> = None;
    for attempt in 0..40 {
        if attempt == 20 {
            spacing = round(spacing * 0.8, 2);
        }
        let mut m = voronoi(rng, spacing);
        assign(rng, &mut m, &samples, k);
        let worst = m
            .crossings(&samples, SAMPLE_STEP_M, k, MIN_CROSSING_M)
            .into_iter()
            .min()
            .unwrap_or(0);
        if worst >= MIN_CROSSINGS {
            return m;
        }
        if best.as_ref().is_none_or(|(b, _)| worst > *b) {
            best = Some((worst, m));
        }
    }
    best.map(|(_, m)| m)
        .unwrap_or_else(|| voronoi(rng, spacing))
}

/// Longitudinal slopes (deg, uphill positive along the driving direction) at the samples.
pub fn path_slopes_deg(hm: &Heightmap, samples: &[([f64; 2], f64)], footprint_m: f64) -> Vec<f64> {
    samples
        .iter()
        .map(|(p, h)| hm.slope_along_deg(p[0], p[1], *h, footprint_m))
        .collect()
}

fn load_err(path: &Path, message: String) -> SimError {
    SimError::LoadData {
        what: "DEM".into(),
        path: path.to_path_buf(),
        message,
    }
}

/// Draws the heightmap: a crop of the real DEM (35 %, plus 0-2 hills) or 4-8 synthetic
/// asymmetric hills along the loop, scaled so the steepest |slope| along the loop is
/// `target_deg`; redrawn (up to 20 times) until at least 20 % of the loop is steeper than
/// 6 deg and at least 8 % climbs more than 6 deg. Roughness is added after the scaling.
pub fn draw_heightmap(
    rng: &mut ChaCha8Rng,
    data_dir: &Path,
    waypoints: &[[f64; 2]],
    footprint_m: f64,
    target_deg: f64,
    terrain_seed: u64,
) -> Result<HeightmapConfig> {
    let samples = loop_samples(waypoints, SAMPLE_STEP_M);
    let origin = [-HALF_SIZE_M, -HALF_SIZE_M];
    let size = [2.0 * HALF_SIZE_M, 2.0 * HALF_SIZE_M];
    let dem_path = data_dir.join(DEM);
    let dem_dims =
        image::image_dimensions(&dem_path).map_err(|e| load_err(&dem_path, e.to_string()))?;
    let mut best: Option<(f64, HeightmapConfig, f64)> = None;
    for _ in 0..20 {
        let mut cfg = HeightmapConfig {
            roughness_m: 0.0,
            ..Default::default()
        };
        let use_dem = rng.gen_bool(0.35);
        let n_hills = if use_dem {
            rng.gen_range(0..=2)
        } else {
            rng.gen_range(4..=8)
        };
        let mut dem_grid = None;
        if use_dem {
            let side = rng.gen_range(25..=70u32).min(dem_dims.0).min(dem_dims.1);
            let x = rng.gen_range(0..=dem_dims.0 - side);
            let y = rng.gen_range(0..=dem_dims.1 - side);
            let crop = [x, y, side, side];
            dem_grid = Some(crate::world::load_dem(&dem_path, Some(crop))?);
            cfg.dem = Some(DemConfig {
                path: dem_path.clone(),
                crop_px: Some(crop),
                relief_m: 1.0,
            });
        }
        for _ in 0..n_hills {
            let (p, heading) = samples[rng.gen_range(0..samples.len())];
            let off = rng.gen_range(-3.0..3.0);
            let c = [p[0] - heading.sin() * off, p[1] + heading.cos() * off];
            let sign = if rng.gen_bool(0.8) { 1.0 } else { -1.0 };
            let h = if use_dem { 0.3 } else { 1.0 };
            cfg.hills.push(HillConfig {
                center_m: [round(c[0], 2), round(c[1], 2)],
                height_m: sign * h * rng.gen_range(0.5..1.0),
                sigma_m: [
                    round(rng.gen_range(2.0..4.5), 2),
                    round(rng.gen_range(3.0..7.0), 2),
                ],
                sigma_back_m: rng.gen_bool(0.7).then(|| round(rng.gen_range(2.0..7.0), 2)),
                rotation_deg: round(rng.gen_range(0.0..360.0), 1),
            });
        }
        let hm = Heightmap::build(&cfg, origin, size, dem_grid, terrain_seed)?;
        let slopes = path_slopes_deg(&hm, &samples, footprint_m);
        let max_abs = slopes.iter().map(|s| s.abs()).fold(0.0, f64::max);
        if max_abs < 0.05 {
            continue;
        }
        // The along-path slope is atan(dz / L) and dz scales with the heights.
        let k = target_deg.to_radians().tan() / max_abs.to_radians().tan();
        let scaled = |s: f64| (k * s.to_radians().tan()).atan().to_degrees();
        let n = slopes.len() as f64;
        let steep = slopes.iter().filter(|s| scaled(s.abs()) > 6.0).count() as f64 / n;
        let climb = slopes.iter().filter(|s| scaled(**s) > 6.0).count() as f64 / n;
        for hill in &mut cfg.hills {
            hill.height_m = round(hill.height_m * k, 3);
        }
        if let Some(d) = cfg.dem.as_mut() {
            d.relief_m = round(k, 3);
        }
        let score = steep.min(2.5 * climb);
        let good = steep >= 0.2 && climb >= 0.08;
        if good || best.as_ref().is_none_or(|(b, _, _)| score > *b) {
            best = Some((score, cfg, max_abs));
        }
        if good {
            break;
        }
    }
    let (_, mut cfg, _) =
        best.ok_or_else(|| load_err(&dem_path, "no usable relief drawn".into()))?;
    cfg.roughness_m = round(rng.gen_range(0.005..0.03), 3);
    cfg.roughness_wavelength_m = round(rng.gen_range(2.0..4.0), 2);
    Ok(cfg)
}

/// Heading (rad) from the first waypoint to the second.
pub fn start_heading(w: &[[f64; 2]]) -> f64 {
    wrap_angle((w[1][1] - w[0][1]).atan2(w[1][0] - w[0][0]))
}
