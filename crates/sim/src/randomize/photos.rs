//! Ground photos of randomized worlds and their tuning / held-out split.
//!
//! In every photo folder the file names are sorted (byte order); even positions (0, 2, ..)
//! form the TUNING set, odd positions the HELD-OUT set. Seeds below
//! [`HELD_OUT_FIRST_SEED`] draw tuning photos only, the others held-out photos only. The Mars
//! panorama is a single photo: tuning crops lie in its left half (x < 1024 px), held-out crops
//! in its right half.

use std::path::{Path, PathBuf};

use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::config::TextureConfig;
use crate::error::{Result, SimError};

/// The first seed of the held-out (judging) worlds; seeds below it are tuning worlds.
pub const HELD_OUT_FIRST_SEED: u64 = 1000;

/// Column of the Mars panorama that splits tuning crops (left) from held-out crops (right).
pub const MARS_SPLIT_X_PX: u32 = 1024;

/// The Mars panorama, relative to the data folder.
pub const MARS_PANORAMA: &str = "mars/stellarium_mars_spirit_husband_hill_pano.png";

/// Which half of the photos a world may use.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PhotoSet {
    /// Even positions of each sorted folder; the left half of the Mars panorama.
    Tuning,
    /// Odd positions of each sorted folder; the right half of the Mars panorama.
    HeldOut,
}

impl PhotoSet {
    /// The set of a randomized world's seed: tuning below 1000, held-out from 1000.
    pub fn of_seed(seed: u64) -> Self {
        if seed < HELD_OUT_FIRST_SEED {
            PhotoSet::Tuning
        } else {
            PhotoSet::HeldOut
        }
    }

    /// Whether a position in a folder's sorted file list belongs to this set.
    pub fn has_position(self, index: usize) -> bool {
        index.is_multiple_of(2) == (self == PhotoSet::Tuning)
    }

    /// Lowercase name: `tuning` or `held-out`.
    pub fn name(self) -> &'static str {
        match self {
            PhotoSet::Tuning => "tuning",
            PhotoSet::HeldOut => "held-out",
        }
    }
}

/// A source of ground photos: a folder (relative to the data folder) or the Mars panorama.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Source {
    /// Terrain-name stem, e.g. `gravel`.
    pub name: &'static str,
    /// Folder relative to the data folder (the panorama's file for Mars).
    pub path: &'static str,
    /// The single-photo Mars panorama (crops) rather than a folder of photos.
    pub mars: bool,
}

/// Every photo source of randomized worlds.
pub const SOURCES: [Source; 9] = [
    folder("asphalt", "textures/deep_pavements/asphalt"),
    folder("compacted", "textures/deep_pavements/compacted"),
    folder("concrete", "textures/deep_pavements/concrete"),
    folder("grass", "textures/deep_pavements/grass"),
    folder("gravel", "textures/deep_pavements/gravel"),
    folder("ground", "textures/deep_pavements/ground"),
    folder("stone", "textures/gimp_patterns"),
    folder("skimage", "textures/skimage"),
    Source {
        name: "mars",
        path: MARS_PANORAMA,
        mars: true,
    },
];

const fn folder(name: &'static str, path: &'static str) -> Source {
    Source {
        name,
        path,
        mars: false,
    }
}

fn is_photo(p: &Path) -> bool {
    p.is_file()
        && p.extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg"))
}

/// The photos of a folder in `set`: file names sorted, even or odd positions kept.
pub fn photos_in(folder: &Path, set: PhotoSet) -> Result<Vec<PathBuf>> {
    let err = |message: String| SimError::LoadData {
        what: "photo folder".into(),
        path: folder.to_path_buf(),
        message,
    };
    let entries = std::fs::read_dir(folder).map_err(|e| err(e.to_string()))?;
    let mut names: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| is_photo(p))
        .collect();
    names.sort_by(|a, b| a.file_name().cmp(&b.file_name()));
    let kept: Vec<PathBuf> = names
        .into_iter()
        .enumerate()
        .filter(|(k, _)| set.has_position(*k))
        .map(|(_, p)| p)
        .collect();
    if kept.is_empty() {
        return Err(err(format!("no {} photos", set.name())));
    }
    Ok(kept)
}

fn round(v: f64, digits: i32) -> f64 {
    let f = 10f64.powi(digits);
    (v * f).round() / f
}

/// Ground band of the Mars panorama in one half: [x_min, x_max) and [y_min, y_max) in px,
/// clear of the sky and the rover deck.
fn mars_band(set: PhotoSet) -> ([u32; 2], [u32; 2]) {
    match set {
        PhotoSet::Tuning => ([20, 1000], [555, 650]),
        PhotoSet::HeldOut => ([MARS_SPLIT_X_PX + 16, 2030], [550, 680]),
    }
}

/// Draws a terrain texture from `source` in `set`: a photo (folders) or a crop (Mars), tiled
/// at 120-300 photo pixels per metre (tile 0.4-3 m) with a gain of 0.85-1.15. Returns the
/// texture and the terrain name.
pub fn draw_texture(
    rng: &mut ChaCha8Rng,
    data_dir: &Path,
    source: &Source,
    set: PhotoSet,
) -> Result<(TextureConfig, String)> {
    let density_px_per_m = rng.gen_range(120.0..300.0);
    let gain = round(rng.gen_range(0.85..1.15), 2);
    let tile = |w: u32| round((w as f64 / density_px_per_m).clamp(0.4, 3.0), 2);
    if source.mars {
        let path = data_dir.join(source.path);
        let (pw, ph) = image::image_dimensions(&path).map_err(|e| SimError::LoadData {
            what: "Mars panorama".into(),
            path: path.clone(),
            message: e.to_string(),
        })?;
        let ([x0, x1], [y0, y1]) = mars_band(set);
        let w = rng.gen_range(160..=240u32);
        let h = rng.gen_range(70..=90u32);
        if x1 > pw || y1 > ph {
            return Err(SimError::LoadData {
                what: "Mars panorama".into(),
                path,
                message: format!("{pw}x{ph} px is smaller than the expected 2048x1024"),
            });
        }
        let x = rng.gen_range(x0..=x1 - w);
        let y = rng.gen_range(y0..=y1 - h);
        let name = "mars_sand".to_string();
        return Ok((
            TextureConfig {
                path,
                crop_px: Some([x, y, w, h]),
                tile_m: tile(w),
                gain,
            },
            name,
        ));
    }
    let photos = photos_in(&data_dir.join(source.path), set)?;
    let path = photos[rng.gen_range(0..photos.len())].clone();
    let (w, _) = image::image_dimensions(&path).map_err(|e| SimError::LoadData {
        what: "ground photo".into(),
        path: path.clone(),
        message: e.to_string(),
    })?;
    let stem = path
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("photo")
        .to_ascii_lowercase();
    let name = match source.name {
        "stone" => stem, // gimp patterns: stone_slate, stone_terra, ...
        "skimage" => format!("skimage_{stem}"),
        n => n.to_string(),
    };
    Ok((
        TextureConfig {
            path,
            crop_px: None,
            tile_m: tile(w),
            gain,
        },
        name,
    ))
}
