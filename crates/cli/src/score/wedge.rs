//! The region AHEAD of the rover: cell centres between `min_m` and `max_m` of horizontal
//! distance from base_link and within `half_angle_deg` of its true heading (bounds inclusive).

/// Slack (m, rad) on the wedge's bounds so that centres exactly on a bound count as inside.
const EPS: f64 = 1e-9;

/// The ahead wedge.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Wedge {
    /// Nearest horizontal distance from base_link (m).
    pub min_m: f64,
    /// Farthest horizontal distance from base_link (m).
    pub max_m: f64,
    /// Largest angle between the bearing of the cell centre and the heading (deg).
    pub half_angle_deg: f64,
}

impl Default for Wedge {
    /// 1-6 m, +-45 deg.
    fn default() -> Self {
        Self {
            min_m: 1.0,
            max_m: 6.0,
            half_angle_deg: 45.0,
        }
    }
}

/// Angle wrapped to (-pi, pi].
fn wrap_rad(a: f64) -> f64 {
    let w = a.rem_euclid(std::f64::consts::TAU);
    if w > std::f64::consts::PI {
        w - std::f64::consts::TAU
    } else {
        w
    }
}

impl Wedge {
    /// True when the point (x, y) is ahead of a rover at (base_x, base_y) heading `heading_rad`.
    pub fn contains(&self, base: (f64, f64), heading_rad: f64, x_m: f64, y_m: f64) -> bool {
        let (dx, dy) = (x_m - base.0, y_m - base.1);
        let d = dx.hypot(dy);
        if d < self.min_m - EPS || d > self.max_m + EPS || d == 0.0 {
            return false;
        }
        let off = wrap_rad(dy.atan2(dx) - heading_rad).abs();
        off <= self.half_angle_deg.to_radians() + EPS
    }

    /// Every odom cell (index floor(x / cell_m), floor(y / cell_m)) whose centre is ahead, with
    /// that centre, in (iy, ix) order.
    pub fn cells(
        &self,
        base: (f64, f64),
        heading_rad: f64,
        cell_m: f64,
    ) -> Vec<((i32, i32), (f64, f64))> {
        let r = self.max_m + cell_m;
        let lo = |v: f64| ((v - r) / cell_m).floor() as i32;
        let hi = |v: f64| ((v + r) / cell_m).floor() as i32;
        let mut out = Vec::new();
        for iy in lo(base.1)..=hi(base.1) {
            for ix in lo(base.0)..=hi(base.0) {
                let c = (
                    (f64::from(ix) + 0.5) * cell_m,
                    (f64::from(iy) + 0.5) * cell_m,
                );
                if self.contains(base, heading_rad, c.0, c.1) {
                    out.push(((ix, iy), c));
                }
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn ring_and_angle_bounds() {
        let w = Wedge::default();
        let b = (0.0, 0.0);
        assert!(w.contains(b, 0.0, 1.0, 0.0));
        assert!(w.contains(b, 0.0, 6.0, 0.0));
        assert!(!w.contains(b, 0.0, 0.99, 0.0));
        assert!(!w.contains(b, 0.0, 6.01, 0.0));
        assert!(!w.contains(b, 0.0, -3.0, 0.0), "behind");
        // 45 deg exactly is in, a little more is out.
        assert!(w.contains(b, 0.0, 3.0, 3.0));
        assert!(!w.contains(b, 0.0, 3.0, 3.1));
        // Heading +90 deg: ahead is +y.
        assert!(w.contains(b, FRAC_PI_2, 0.0, 3.0));
        assert!(!w.contains(b, FRAC_PI_2, 3.0, 0.0));
        // Wrap-around: heading 179 deg, point at bearing -179 deg is 2 deg off.
        let h = 179f64.to_radians();
        let p = (-179f64).to_radians();
        assert!(w.contains(b, h, 3.0 * p.cos(), 3.0 * p.sin()));
    }

    #[test]
    fn cells_ahead_are_exactly_the_centres_in_the_wedge() {
        let w = Wedge::default();
        let base = (0.2, 0.2); // the centre of cell (0, 0)
        let cells = w.cells(base, 0.0, 0.4);
        // Along the heading (iy = 0) the centres are 0.4 ix m ahead: ix = 3..=15 (1.2 .. 6.0 m).
        let row0: Vec<i32> = cells
            .iter()
            .filter(|(i, _)| i.1 == 0)
            .map(|(i, _)| i.0)
            .collect();
        assert_eq!(row0, (3..=15).collect::<Vec<_>>());
        // Brute force over a big square agrees.
        let mut n = 0;
        for iy in -30..30 {
            for ix in -30..30 {
                let c = ((ix as f64 + 0.5) * 0.4, (iy as f64 + 0.5) * 0.4);
                let (dx, dy) = (c.0 - base.0, c.1 - base.1);
                let d = dx.hypot(dy);
                let ang = dy.atan2(dx).abs().to_degrees();
                if (1.0 - 1e-9..=6.0 + 1e-9).contains(&d) && ang <= 45.0 + 1e-9 {
                    n += 1;
                    assert!(cells.iter().any(|(i, _)| *i == (ix, iy)), "{ix} {iy}");
                }
            }
        }
        assert_eq!(cells.len(), n);
        // Roughly the wedge's area over the cell area: (pi/4)(36 - 1) / 0.16 = 172.
        assert!((150..=195).contains(&n), "{n}");
    }
}
