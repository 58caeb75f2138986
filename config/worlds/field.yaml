# A world where appearance alone is ambiguous (the paper's case for automatic supervision):
#   slipmap sim --world config/worlds/field.yaml --seconds 240 --seed 1 --encoding rgb8 --out bags/field
# Same 20 m x 20 m square loop as park.yaml. Soil and sand are two reddish 'ground' photos whose
# cell-mean normalised colour (rg) differs by only ~(0.002, 0.002), about 1.5-2 cluster widths, so a
# vision-only GMM merges them, but they slip very differently uphill (about 20 % vs 56 % at 14 deg).
# Their two sides (B, D) carry two ~14-16 deg hills each so that enough samples show the difference.
# Asphalt and gravel are both grey but separable in rg (0.346 vs 0.327 in r); they get one hill each.
# Two-lap (240 s, 320x240 rgb8) replays with the default params (n_classes 0: BIC), class error and
# slip MAE % as unsupervised / automatic / supervised:
#   seed 1: 25.5 / 4.3 / 4.3 and 3.18 / 1.94 / 1.89 (gap closed 96 % slip, 100 % class)
#   seed 2:  4.4 / 3.8 / 4.4 and 1.48 / 1.45 / 1.46 (vision alone separated them: no gap)
#   seed 3: 24.5 / 3.7 / 8.5 and 3.03 / 1.53 / 1.97 (automatic beats supervised)
# Slope RMS 0.97-1.06 deg, slip-measurement RMS 1.15-1.23 %.
# Every field and its default is documented in crates/sim/README.md (crates/sim/src/config.rs).
name: field
origin_m: [-8.0, -8.0]
size_m: [36.0, 36.0]
terrain_seed: 7
heightmap:
  resolution_m: 0.1
  roughness_m: 0.02
  roughness_wavelength_m: 3.0
  hills:
    # side A->B (heading +x), asphalt, ~15 deg
    - {center_m: [6.0, 0.0], height_m: 1.3, sigma_m: [2.5, 5.0], sigma_back_m: 7.0, rotation_deg: 0}
    # side B->C (heading +y), sand, two hills of ~15 deg (steep descent behind each)
    - {center_m: [20.0, 5.0], height_m: 1.4, sigma_m: [3.2, 5.0], sigma_back_m: 4.0, rotation_deg: 90}
    - {center_m: [20.0, 14.0], height_m: 1.4, sigma_m: [3.2, 5.0], sigma_back_m: 4.0, rotation_deg: 90}
    # side C->D (heading -x), gravel, ~15 deg
    - {center_m: [14.0, 20.0], height_m: 1.3, sigma_m: [2.5, 5.0], sigma_back_m: 7.0, rotation_deg: 180}
    # side D->A (heading -y), soil, two hills of ~14 deg (steep descent behind each)
    - {center_m: [0.0, 15.0], height_m: 1.5, sigma_m: [3.2, 5.0], sigma_back_m: 4.0, rotation_deg: 270}
    - {center_m: [0.0, 6.0], height_m: 1.5, sigma_m: [3.2, 5.0], sigma_back_m: 4.0, rotation_deg: 270}
terrains:
  # Class ids follow this order: 0 soil, 1 gravel, 2 asphalt, 3 sand.
  - name: soil
    # bottom half of park's soil photo; rendered cell rg about (0.465, 0.315)
    texture: {path: ../../../shared/data/textures/deep_pavements/ground/36a7be20ee5d0b17804cb277e02452b0.png, crop_px: [0, 169, 332, 169], tile_m: 1.0}
    slip: {model: logistic, max_pct: 60, center_deg: 17, scale_deg: 4.5}
  - name: gravel
    # park's gravel; rendered cell rg about (0.327, 0.329)
    texture: {path: ../../../shared/data/textures/deep_pavements/gravel/142a2508bdc1e4cd8670179d52ea6816.png, tile_m: 0.8}
    slip: {model: polynomial, coeffs_pct: [0.0, 0.2, 0.04]}
  - name: asphalt
    # park's asphalt; rendered cell rg about (0.347, 0.332)
    texture: {path: ../../../shared/data/textures/deep_pavements/asphalt/14b9b109fb55a8b6a52aec29edb89258.png, tile_m: 1.2}
    slip: {model: polynomial, coeffs_pct: [1.0, 0.1, 0.01]}
  - name: sand
    # a second reddish ground photo, confusable with soil; rendered cell rg about (0.467, 0.313).
    # A slightly gentler sand curve than the paper's (100 %, 12 deg, 3 deg) to limit the effect of slope error.
    texture: {path: ../../../shared/data/textures/deep_pavements/ground/352d3d8839cc29cc2a11657ce069f9e1.png, tile_m: 1.0}
    slip: {model: logistic, max_pct: 100, center_deg: 13, scale_deg: 4}
class_map:
  base: soil
  edge_noise_m: 0.3
  patches:
    - {terrain: asphalt, rect: {min_m: [-4.0, -3.0], max_m: [17.5, 3.0]}}
    - {terrain: sand, rect: {min_m: [17.5, -1.0], max_m: [24.0, 17.5]}}
    - {terrain: gravel, rect: {min_m: [2.0, 17.5], max_m: [24.0, 24.0]}}
    # off-path patches, seen at the corners
    - {terrain: sand, circle: {center_m: [10.0, 10.0], radius_m: 3.0}}
    - {terrain: gravel, circle: {center_m: [-5.0, 6.0], radius_m: 2.0}}
    - {terrain: asphalt, circle: {center_m: [26.0, 24.0], radius_m: 2.5}}
slip_noise:
  std_pct: 3.0
  correlation_s: 0.5
  outlier_rate_hz: 0.01
  outlier_duration_s: 1.5
rover:
  wheel_radius_m: 0.25
  track_width_m: 0.75
  footprint_length_m: 1.0
  speed_mps: 0.7
  max_yaw_rate_rps: 0.6
  lookahead_m: 1.5
  waypoints_m: [[0.0, 0.0], [20.0, 0.0], [20.0, 20.0], [0.0, 20.0]]
  loop_path: true
sensors:
  camera:
    width: 640
    height: 480
    hfov_deg: 70
    baseline_m: 0.12
    mount_xyz_m: [0.2, 0.06, 1.0]
    pitch_down_deg: 35
    rate_hz: 10
    encoding: mono8
