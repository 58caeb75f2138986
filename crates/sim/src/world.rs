//! A loaded world: config, heightmap, class map, textures and slip curves.

use std::path::{Path, PathBuf};

use crate::config::{SlipCurve, WorldConfig};
use crate::error::{Result, SimError};
use crate::terrain::{ClassMap, Heightmap};
use crate::texture::Texture;

/// Side of a truth-grid cell (m), the project's cell (DESIGN.md section 4).
pub const CELL_M: f64 = 0.4;

/// One terrain kind, ready to render and to drive on.
#[derive(Debug, Clone)]
pub struct Terrain {
    /// Terrain name, e.g. "sand".
    pub name: String,
    /// Tiled ground photo.
    pub texture: Texture,
    /// Noise-free slip curve (% against deg).
    pub slip: SlipCurve,
}

/// A ready-to-simulate world.
#[derive(Debug, Clone)]
pub struct World {
    /// The parsed, checked config.
    pub config: WorldConfig,
    /// Folder that relative paths in the config are resolved against.
    pub base_dir: PathBuf,
    /// Elevation.
    pub heightmap: Heightmap,
    /// Terrain class per raster cell.
    pub class_map: ClassMap,
    /// Terrains in class-id order.
    pub terrains: Vec<Terrain>,
}

fn resolve(base_dir: &Path, p: &Path) -> PathBuf {
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        base_dir.join(p)
    }
}

pub(crate) fn load_dem(path: &Path, crop_px: Option<[u32; 4]>) -> Result<(usize, usize, Vec<f64>)> {
    let err = |message: String| SimError::LoadData {
        what: "DEM".into(),
        path: path.to_path_buf(),
        message,
    };
    if !path.exists() {
        return Err(err("file not found".into()));
    }
    let img = image::open(path)
        .map_err(|e| err(e.to_string()))?
        .to_luma16();
    let (x, y, w, h) = match crop_px {
        Some([x, y, w, h]) => {
            if w < 2 || h < 2 || x + w > img.width() || y + h > img.height() {
                return Err(err(format!(
                    "crop [{x}, {y}, {w}, {h}] does not fit the {}x{} grid",
                    img.width(),
                    img.height()
                )));
            }
            (x, y, w, h)
        }
        None => (0, 0, img.width(), img.height()),
    };
    let mut v = Vec::with_capacity((w * h) as usize);
    for r in y..y + h {
        for c in x..x + w {
            v.push(img.get_pixel(c, r).0[0] as f64);
        }
    }
    Ok((w as usize, h as usize, v))
}

impl World {
    /// Reads, checks and builds the world in a yaml file (relative paths against its folder).
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| SimError::ReadWorld {
            path: path.to_path_buf(),
            source,
        })?;
        let config = WorldConfig::from_yaml_str(&text, path)?;
        let base_dir = path
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_else(|| PathBuf::from("."));
        Self::from_config(config, &base_dir)
    }

    /// Checks and builds a world from a parsed config; relative paths are resolved against `base_dir`.
    pub fn from_config(config: WorldConfig, base_dir: &Path) -> Result<Self> {
        config.check()?;
        let dem = match &config.heightmap.dem {
            Some(d) => Some(load_dem(&resolve(base_dir, &d.path), d.crop_px)?),
            None => None,
        };
        let heightmap = Heightmap::build(
            &config.heightmap,
            config.origin_m,
            config.size_m,
            dem,
            config.terrain_seed,
        )?;
        let names: Vec<String> = config.terrains.iter().map(|t| t.name.clone()).collect();
        let class_map = ClassMap::build(
            &config.class_map,
            &names,
            config.origin_m,
            config.size_m,
            config.terrain_seed,
        )?;
        let mut terrains = Vec::with_capacity(config.terrains.len());
        for t in &config.terrains {
            let texture = Texture::load(
                &resolve(base_dir, &t.texture.path),
                t.texture.crop_px,
                t.texture.tile_m,
                t.texture.gain,
                &format!("texture of terrain {}", t.name),
            )?;
            terrains.push(Terrain {
                name: t.name.clone(),
                texture,
                slip: t.slip.clone(),
            });
        }
        Ok(Self {
            config,
            base_dir: base_dir.to_path_buf(),
            heightmap,
            class_map,
            terrains,
        })
    }

    /// Terrain class id at a point in `odom` (m).
    pub fn class_at(&self, x_m: f64, y_m: f64) -> usize {
        self.class_map.class_at(x_m, y_m) as usize
    }

    /// Truth per 0.4 m cell (index floor(x/0.4), floor(y/0.4)) covering the world.
    pub fn truth_grid(&self) -> TruthGrid {
        let b = self.heightmap.bounds_m();
        let ix0 = (b[0] / CELL_M).ceil() as i32;
        let iy0 = (b[1] / CELL_M).ceil() as i32;
        let ix1 = (b[2] / CELL_M).floor() as i32; // exclusive
        let iy1 = (b[3] / CELL_M).floor() as i32;
        let nx = (ix1 - ix0).max(0) as usize;
        let ny = (iy1 - iy0).max(0) as usize;
        let mut g = TruthGrid {
            ix0,
            iy0,
            nx,
            ny,
            class_id: vec![0; nx * ny],
            elevation_m: vec![0.0; nx * ny],
            dzdx: vec![0.0; nx * ny],
            dzdy: vec![0.0; nx * ny],
            slope_deg: vec![0.0; nx * ny],
        };
        let k = self.terrains.len();
        for j in 0..ny {
            for i in 0..nx {
                let cx = (ix0 + i as i32) as f64 * CELL_M + 0.5 * CELL_M;
                let cy = (iy0 + j as i32) as f64 * CELL_M + 0.5 * CELL_M;
                // Majority class over a 4x4 sub-sampling of the cell.
                let mut votes = vec![0u32; k];
                for sy in 0..4 {
                    for sx in 0..4 {
                        let x = cx + (sx as f64 - 1.5) * 0.1;
                        let y = cy + (sy as f64 - 1.5) * 0.1;
                        votes[self.class_at(x, y).min(k - 1)] += 1;
                    }
                }
                let mut best = 0;
                for (c, v) in votes.iter().enumerate() {
                    if *v > votes[best] {
                        best = c;
                    }
                }
                let (z, gx, gy) = self.heightmap.plane_fit(cx, cy, 3.0 * CELL_M);
                let n = j * nx + i;
                g.class_id[n] = best as u8;
                g.elevation_m[n] = z as f32;
                g.dzdx[n] = gx as f32;
                g.dzdy[n] = gy as f32;
                g.slope_deg[n] = (gx * gx + gy * gy).sqrt().atan().to_degrees() as f32;
            }
        }
        g
    }
}

/// Ground truth per 0.4 m cell of `odom`: class, elevation, 3x3-cell plane slope.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthGrid {
    /// Cell index x of column 0 (cell = floor(x / 0.4)).
    pub ix0: i32,
    /// Cell index y of row 0.
    pub iy0: i32,
    /// Columns.
    pub nx: usize,
    /// Rows.
    pub ny: usize,
    /// Majority terrain class id per cell, row-major (`row * nx + col`).
    pub class_id: Vec<u8>,
    /// Mean elevation (m) of the 1.2 m square around the cell centre.
    pub elevation_m: Vec<f32>,
    /// Plane-fit dz/dx over the cell and its 8 neighbours.
    pub dzdx: Vec<f32>,
    /// Plane-fit dz/dy over the cell and its 8 neighbours.
    pub dzdy: Vec<f32>,
    /// Steepest slope (deg) of that plane; the longitudinal slope along heading psi is
    /// atan(dzdx cos psi + dzdy sin psi).
    pub slope_deg: Vec<f32>,
}
