# A small world for fast tests: an 11 m straight drive over one hill; the climb is sand
# (x 2.5..6), the rest gravel.
name: tiny
origin_m: [-3.0, -4.0]
size_m: [16.0, 8.0]
heightmap:
  resolution_m: 0.1
  roughness_m: 0.0
  hills:
    - {center_m: [6.0, 0.0], height_m: 0.8, sigma_m: [2.0, 4.0], sigma_back_m: 3.0}
terrains:
  - name: gravel
    texture: {path: ../../../shared/data/textures/deep_pavements/gravel/142a2508bdc1e4cd8670179d52ea6816.png, tile_m: 0.8}
    slip: {model: polynomial, coeffs_pct: [0.0, 0.2, 0.04]}
  - name: sand
    texture: {path: ../../../shared/data/mars/stellarium_mars_spirit_husband_hill_pano.png, crop_px: [1660, 560, 200, 90], tile_m: 1.5}
    slip: {model: logistic, max_pct: 100, center_deg: 12, scale_deg: 3}
class_map:
  base: gravel
  patches:
    - {terrain: sand, rect: {min_m: [2.5, -4.0], max_m: [6.0, 4.0]}}
rover:
  speed_mps: 0.6
  waypoints_m: [[0.0, 0.0], [11.0, 0.0]]
  loop_path: false
sensors:
  camera: {width: 160, height: 120, hfov_deg: 70}
