# The default demo world of slipmap (DESIGN.md section 6):
#   slipmap sim --world config/worlds/park.yaml --seconds 120 --seed 1 --out bags/park
# A 20 m x 20 m square loop, one asymmetric hill per side: the rover climbs a steep face
# (up to ~20 deg) and descends a gentle one (about -5 to -8 deg). Sides: asphalt, sand, gravel,
# soil, in driving order; a 120 s drive at 0.7 m/s crosses all four.
# Every field and its default is documented in crates/sim/README.md (crates/sim/src/config.rs).
name: park
origin_m: [-8.0, -8.0]
size_m: [36.0, 36.0]
terrain_seed: 7
heightmap:
  resolution_m: 0.1
  roughness_m: 0.02
  roughness_wavelength_m: 3.0
  hills:
    # side A->B (heading +x), asphalt, ~8 deg
    - {center_m: [6.0, 0.0], height_m: 0.58, sigma_m: [2.5, 5.0], sigma_back_m: 7.0, rotation_deg: 0}
    # side B->C (heading +y), sand, ~13 deg
    - {center_m: [20.0, 6.0], height_m: 0.95, sigma_m: [2.5, 5.0], sigma_back_m: 7.0, rotation_deg: 90}
    # side C->D (heading -x), gravel, ~20 deg
    - {center_m: [14.0, 20.0], height_m: 1.5, sigma_m: [2.5, 5.0], sigma_back_m: 7.0, rotation_deg: 180}
    # side D->A (heading -y), soil, ~17 deg
    - {center_m: [0.0, 14.0], height_m: 1.26, sigma_m: [2.5, 5.0], sigma_back_m: 7.0, rotation_deg: 270}
terrains:
  # Class ids follow this order: 0 soil, 1 gravel, 2 asphalt, 3 sand.
  # Curves: the paper's MER-like curves (shared/ref/README.md) plus asphalt.
  - name: soil
    texture: {path: ../../../shared/data/textures/deep_pavements/ground/36a7be20ee5d0b17804cb277e02452b0.png, tile_m: 1.0}
    slip: {model: logistic, max_pct: 60, center_deg: 17, scale_deg: 4.5}
  - name: gravel
    texture: {path: ../../../shared/data/textures/deep_pavements/gravel/142a2508bdc1e4cd8670179d52ea6816.png, tile_m: 0.8}
    slip: {model: polynomial, coeffs_pct: [0.0, 0.2, 0.04]}
  - name: asphalt
    texture: {path: ../../../shared/data/textures/deep_pavements/asphalt/14b9b109fb55a8b6a52aec29edb89258.png, tile_m: 1.2}
    slip: {model: polynomial, coeffs_pct: [1.0, 0.1, 0.01]}
  - name: sand
    # A crop of the real Spirit (MER) Husband Hill panorama: wind-blown sand.
    texture: {path: ../../../shared/data/mars/stellarium_mars_spirit_husband_hill_pano.png, crop_px: [1660, 560, 200, 90], tile_m: 1.5}
    slip: {model: logistic, max_pct: 100, center_deg: 12, scale_deg: 3}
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
