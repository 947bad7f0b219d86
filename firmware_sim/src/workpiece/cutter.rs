//! The cutter's geometry, and the material it removes.
//!
//! The cutter lies along the arm's z axis (the Z ball screw's; the grid's k axis), its point
//! at the arm's cutter position (`Plant::forward`):
//! - the thesis's end mill (7.5): a cylinder of the flute length above its flat end, the
//!   point the centre of the flat end (the shank above the flutes is taken to stay clear of
//!   the material);
//! - a ball burr: a sphere about the point.
//!
//! Removal: while the spindle runs, the solid swept from the last pose that removed material
//! to the new one empties every voxel whose centre it covers. The sweep is taken in pieces of
//! at most a quarter voxel, each the union of the solid at its two ends (the true sweep of a
//! translating convex solid differs from that union by a sliver under 1 % of a voxel thick).
//! Every voxel covered at a piece's start was emptied by the piece before, so each piece
//! visits only what its end covers and its start did not: per tick, the columns that the
//! cutter's rim moves into and the layers its ends move into.

use super::grid::Grid;
use super::material::MATERIALS;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

fn two() -> u32 {
    2
}

/// The cutter, from the scenario.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum CutterConfig {
    /// A flat-ended end mill (the thesis's: 5 mm).
    EndMill {
        diameter_m: f64,
        flute_length_m: f64,
        #[serde(default = "two")]
        flutes: u32,
    },
    /// A ball-ended burr.
    Ball {
        diameter_m: f64,
        #[serde(default = "two")]
        flutes: u32,
    },
}

/// The cutter's diameter, m: 0.5–20 mm.
pub const DIAMETER_M: (f64, f64) = (0.5e-3, 20e-3);
/// The end mill's flute length, m: 0.5–60 mm.
pub const FLUTE_LENGTH_M: (f64, f64) = (0.5e-3, 60e-3);
/// The number of flutes: 1–12.
pub const FLUTES: (u32, u32) = (1, 12);

impl CutterConfig {
    /// The thesis's cutter (7.5): a 5 mm end mill; 13 mm of flute (a stock 5 mm end mill's,
    /// assumed) and two flutes (assumed).
    pub const THESIS: CutterConfig = CutterConfig::EndMill { diameter_m: 0.005, flute_length_m: 0.013, flutes: 2 };

    pub fn diameter_m(&self) -> f64 {
        match *self {
            CutterConfig::EndMill { diameter_m, .. } | CutterConfig::Ball { diameter_m, .. } => diameter_m,
        }
    }

    pub fn flutes(&self) -> u32 {
        match *self {
            CutterConfig::EndMill { flutes, .. } | CutterConfig::Ball { flutes, .. } => flutes,
        }
    }

    pub fn validate(&self) -> Result<(), String> {
        let d = self.diameter_m();
        if !(d.is_finite() && (DIAMETER_M.0..=DIAMETER_M.1).contains(&d)) {
            return Err(format!("cutting.cutter.diameter_m = {d}: must be between {} and {} m (0.5–20 mm)", DIAMETER_M.0, DIAMETER_M.1));
        }
        if let CutterConfig::EndMill { flute_length_m: l, .. } = *self {
            if !(l.is_finite() && (FLUTE_LENGTH_M.0..=FLUTE_LENGTH_M.1).contains(&l)) {
                return Err(format!("cutting.cutter.flute_length_m = {l}: must be between {} and {} m (0.5–60 mm)", FLUTE_LENGTH_M.0, FLUTE_LENGTH_M.1));
            }
        }
        let z = self.flutes();
        if !(FLUTES.0..=FLUTES.1).contains(&z) {
            return Err(format!("cutting.cutter.flutes = {z}: must be between {} and {}", FLUTES.0, FLUTES.1));
        }
        Ok(())
    }
}

/// The cutter's solid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    /// Radius and flute length, m: points within the radius of the axis, from the flat end
    /// up the flute length.
    EndMill { radius: f64, length: f64 },
    /// Radius, m: points within it of the centre.
    Ball { radius: f64 },
}

impl Shape {
    pub fn of(config: &CutterConfig) -> Shape {
        match *config {
            CutterConfig::EndMill { diameter_m, flute_length_m, .. } => Shape::EndMill { radius: 0.5 * diameter_m, length: flute_length_m },
            CutterConfig::Ball { diameter_m, .. } => Shape::Ball { radius: 0.5 * diameter_m },
        }
    }

    pub fn radius(&self) -> f64 {
        match *self {
            Shape::EndMill { radius, .. } | Shape::Ball { radius } => radius,
        }
    }

    /// The solid's z extent above and below its point, m: (below, above).
    pub fn z_extent(&self) -> (f64, f64) {
        match *self {
            Shape::EndMill { length, .. } => (0.0, length),
            Shape::Ball { radius } => (radius, radius),
        }
    }

    /// The solid's volume, m³.
    pub fn volume_m3(&self) -> f64 {
        match *self {
            Shape::EndMill { radius, length } => core::f64::consts::PI * radius * radius * length,
            Shape::Ball { radius } => 4.0 / 3.0 * core::f64::consts::PI * radius.powi(3),
        }
    }

    /// Whether the point p lies in the solid with its point at `at`.
    pub fn contains(&self, at: &Vector3<f64>, p: &Vector3<f64>) -> bool {
        let d = p - at;
        match *self {
            Shape::EndMill { radius, length } => d[0] * d[0] + d[1] * d[1] <= radius * radius && (0.0..=length).contains(&d[2]),
            Shape::Ball { radius } => d.norm_squared() <= radius * radius,
        }
    }
}

/// An index range [lo, hi], possibly empty.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Span(Option<(usize, usize)>);

impl Span {
    /// The parts of `self` outside `other`: up to two spans.
    fn minus(self, other: Span) -> [Span; 2] {
        match (self.0, other.0) {
            (None, _) => [Span(None), Span(None)],
            (Some(a), None) => [Span(Some(a)), Span(None)],
            (Some((a0, a1)), Some((b0, b1))) => {
                let below = if a0 < b0 { Some((a0, a1.min(b0 - 1))) } else { None };
                let above = if a1 > b1 { Some((a0.max(b1 + 1), a1)) } else { None };
                [Span(below), Span(above)]
            }
        }
    }
}

/// The x extent of the chord that row y cuts through the disc of `radius` about the
/// horizontal point c, or None.
fn chord(c: &Vector3<f64>, radius: f64, y: f64) -> Option<(f64, f64)> {
    let dy = y - c[1];
    let r2 = radius * radius - dy * dy;
    if r2 < 0.0 {
        return None;
    }
    let half = r2.sqrt();
    Some((c[0] - half, c[0] + half))
}

/// The columns of row j whose centres lie in a chord.
fn columns_in(grid: &Grid, chord: Option<(f64, f64)>) -> Span {
    Span(chord.and_then(|(a, b)| grid.index_range(0, a, b)))
}

/// The interval of t in [0, 1] over which the horizontal point (x, y) lies within `radius`
/// of the axis moving from `from` to `to` (a quadratic in t).
fn inside_disc(x: f64, y: f64, from: &Vector3<f64>, to: &Vector3<f64>, radius: f64) -> Option<(f64, f64)> {
    let (dx, dy) = (to[0] - from[0], to[1] - from[1]);
    let (wx, wy) = (x - from[0], y - from[1]);
    let a = dx * dx + dy * dy;
    let c = wx * wx + wy * wy - radius * radius;
    if a <= 1e-30 {
        return (c <= 0.0).then_some((0.0, 1.0));
    }
    let b = -2.0 * (wx * dx + wy * dy);
    let disc = b * b - 4.0 * a * c;
    if disc < 0.0 {
        return None;
    }
    let sq = disc.sqrt();
    let (t0, t1) = (((-b - sq) / (2.0 * a)).max(0.0), ((-b + sq) / (2.0 * a)).min(1.0));
    (t0 <= t1).then_some((t0, t1))
}

/// The z extent that the end mill sweeps in the column at (x, y) moving from `from` to `to`:
/// its flutes span [z, z + length] over the interval it covers the column.
fn end_mill_column(x: f64, y: f64, from: &Vector3<f64>, to: &Vector3<f64>, radius: f64, length: f64) -> Option<(f64, f64)> {
    let (t0, t1) = inside_disc(x, y, from, to, radius)?;
    let (z0, z1) = (from[2] + t0 * (to[2] - from[2]), from[2] + t1 * (to[2] - from[2]));
    Some((z0.min(z1), z0.max(z1) + length))
}

/// The z extent of the ball at `at` in the column at (x, y), or None.
fn ball_column(x: f64, y: f64, at: &Vector3<f64>, radius: f64) -> Option<(f64, f64)> {
    let (dx, dy) = (x - at[0], y - at[1]);
    let r2 = radius * radius - dx * dx - dy * dy;
    (r2 >= 0.0).then(|| (at[2] - r2.sqrt(), at[2] + r2.sqrt()))
}

/// The z extent that the ball sweeps in the column at (x, y) moving from `from` to `to`:
/// the column's intersection with the capsule, the union of the two end balls and the
/// cylinder between them.
fn capsule_column(x: f64, y: f64, from: &Vector3<f64>, to: &Vector3<f64>, radius: f64) -> Option<(f64, f64)> {
    let mut span: Option<(f64, f64)> = None;
    let mut join = |s: Option<(f64, f64)>| {
        if let Some((a, b)) = s {
            span = Some(span.map_or((a, b), |(c, d)| (c.min(a), d.max(b))));
        }
    };
    join(ball_column(x, y, from, radius));
    join(ball_column(x, y, to, radius));
    let d = to - from;
    let len = d.norm();
    if len > 0.0 {
        let e = d / len;
        // The column's point z = from.z + u: its distance² to the axis is A u² + B u + C,
        // its position along the axis s0 + u e_z.
        let (wx, wy) = (x - from[0], y - from[1]);
        let s0 = wx * e[0] + wy * e[1];
        let (qa, qb, qc) = (1.0 - e[2] * e[2], -2.0 * s0 * e[2], wx * wx + wy * wy - s0 * s0 - radius * radius);
        let round = if qa <= 1e-12 {
            (qc <= 0.0).then_some((f64::NEG_INFINITY, f64::INFINITY))
        } else {
            let disc = qb * qb - 4.0 * qa * qc;
            (disc >= 0.0).then(|| ((-qb - disc.sqrt()) / (2.0 * qa), (-qb + disc.sqrt()) / (2.0 * qa)))
        };
        let slab = if e[2].abs() > 1e-12 {
            let (a, b) = (-s0 / e[2], (len - s0) / e[2]);
            Some((a.min(b), a.max(b)))
        } else {
            (0.0..=len).contains(&s0).then_some((f64::NEG_INFINITY, f64::INFINITY))
        };
        if let (Some((a, b)), Some((c, d))) = (round, slab) {
            let (lo, hi) = (a.max(c), b.min(d));
            if lo <= hi {
                join(Some((from[2] + lo, from[2] + hi)));
            }
        }
    }
    span
}

/// The layers whose centres lie in a z extent.
fn layers(grid: &Grid, z: Option<(f64, f64)>) -> Span {
    Span(z.and_then(|(a, b)| grid.k_range(a, b)))
}

/// Empties the voxels the solid sweeps moving from `from` to `to` that it did not cover at
/// `from` (all it covers at `to` when `from` is None); the material removed is counted into
/// `removed`. `from` is at most a quarter voxel from `to` (see [`sweep`]).
fn clear_piece(grid: &mut Grid, shape: &Shape, from: Option<&Vector3<f64>>, to: &Vector3<f64>, removed: &mut [u64; MATERIALS]) {
    let r = shape.radius();
    let (z_below, z_above) = shape.z_extent();
    let start = from.unwrap_or(to);
    let (lo, hi) = (start[2].min(to[2]) - z_below, start[2].max(to[2]) + z_above);
    if grid.k_range(lo, hi).is_none() {
        return;
    }
    let Some((j0, j1)) = grid.index_range(1, start[1].min(to[1]) - r, start[1].max(to[1]) + r) else {
        return;
    };
    let h = grid.spec().voxel_m;
    // For the end mill: whether the flutes span the same layers at both ends, and how far
    // past the two ends' chords the sweep can bulge in a row (under d²/R; twice that).
    let same_layers = from.is_some_and(|f| layers(grid, Some((f[2], f[2] + z_above))) == layers(grid, Some((to[2], to[2] + z_above))));
    let bulge = from.map_or(0.0, |f| 2.0 * (to - f).xy().norm_squared() / r) + 1e-12;
    for j in j0..=j1 {
        let y = grid.centre_coord(1, j);
        let (now, before) = (chord(to, r, y), from.and_then(|f| chord(f, r, y)));
        // The columns the swept solid may reach in this row: the two chords' hull and a
        // column more each side (the sweep bulges past the two ends' union by a sliver).
        let reach = match (now, before) {
            (Some((a, b)), Some((c, d))) => (a.min(c), b.max(d)),
            (Some(s), None) | (None, Some(s)) => s,
            (None, None) => continue,
        };
        match *shape {
            Shape::EndMill { length, .. } => {
                let (cols_now, cols_before) = (columns_in(grid, now), columns_in(grid, before));
                // Most rows at most ticks: the same columns at both ends, the same layers, and
                // no column centre in the bulge: nothing new (checked before the row's reach).
                if same_layers && cols_now == cols_before && Span(grid.index_range(0, reach.0 - bulge, reach.1 + bulge)) == cols_now {
                    continue;
                }
                let Some((i0, i1)) = grid.index_range(0, reach.0 - h, reach.1 + h) else {
                    continue;
                };
                // Columns in both discs: the flutes span the same layers in each, so they gain
                // the layers the ends moved into. Every other column: its exact sweep, less
                // what it held at `from`.
                let both = match (cols_now.0, cols_before.0) {
                    (Some((a, b)), Some((c, d))) if a.max(c) <= b.min(d) => Some((a.max(c), b.min(d))),
                    _ => None,
                };
                if let (Some((o0, o1)), Some(f)) = (both, from) {
                    let gained = layers(grid, Some((to[2], to[2] + length))).minus(layers(grid, Some((f[2], f[2] + length))));
                    for part in gained {
                        if let Some((k0, k1)) = part.0 {
                            for i in o0..=o1 {
                                grid.clear(i, j, k0, k1, removed);
                            }
                        }
                    }
                }
                for i in i0..=i1 {
                    if both.is_some_and(|(o0, o1)| (o0..=o1).contains(&i)) {
                        continue;
                    }
                    let x = grid.centre_coord(0, i);
                    let swept = end_mill_column(x, y, start, to, r, length);
                    let held = from.and_then(|f| end_mill_column(x, y, f, f, r, length));
                    clear_layers(grid, i, j, layers(grid, swept).minus(layers(grid, held)), removed);
                }
            }
            Shape::Ball { .. } => {
                let Some((i0, i1)) = grid.index_range(0, reach.0 - h, reach.1 + h) else {
                    continue;
                };
                for i in i0..=i1 {
                    let x = grid.centre_coord(0, i);
                    let held = from.and_then(|f| ball_column(x, y, f, r));
                    let swept = match from {
                        Some(f) => capsule_column(x, y, f, to, r),
                        None => ball_column(x, y, to, r),
                    };
                    clear_layers(grid, i, j, layers(grid, swept).minus(layers(grid, held)), removed);
                }
            }
        }
    }
}

fn clear_layers(grid: &mut Grid, i: usize, j: usize, parts: [Span; 2], removed: &mut [u64; MATERIALS]) {
    for part in parts {
        if let Some((k0, k1)) = part.0 {
            grid.clear(i, j, k0, k1, removed);
        }
    }
}

/// Empties what the solid sweeps moving straight from `from` to `to` (base frame, m), or, when
/// `from` is None (the spindle has just started), what it covers at `to`. Counts the voxels
/// removed of each material into `removed`.
pub fn sweep(grid: &mut Grid, shape: &Shape, from: Option<&Vector3<f64>>, to: &Vector3<f64>, removed: &mut [u64; MATERIALS]) {
    let Some(from) = from else {
        clear_piece(grid, shape, None, to, removed);
        return;
    };
    let step = 0.25 * grid.spec().voxel_m;
    let d = to - from;
    // A bounded count: a jump of more than 10,000 quarter-voxels (0.5 m at 0.2 mm) is cut in
    // longer pieces rather than stall the tick.
    let pieces = ((d.norm() / step).ceil() as usize).clamp(1, 10_000);
    let mut last = *from;
    for s in 1..=pieces {
        let p = from + d * (s as f64 / pieces as f64);
        clear_piece(grid, shape, Some(&last), &p, removed);
        last = p;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::workpiece::grid::GridSpec;

    fn full(h: f64) -> Grid {
        let spec = GridSpec::covering(&Vector3::zeros(), &Vector3::new(0.01, 0.01, 0.01), h, "v").unwrap();
        Grid::filled(spec, |_| 1)
    }

    /// Whether some pose on the segment a → b covers p, by the poses' parameter t: for the end
    /// mill the t within the radius of p (a quadratic) must meet the t that puts p within the
    /// flutes' height (linear); for the ball, p within the radius of the segment.
    fn swept(shape: &Shape, a: &Vector3<f64>, b: &Vector3<f64>, p: &Vector3<f64>) -> bool {
        let d = b - a;
        let w = p - a;
        match *shape {
            Shape::Ball { radius } => {
                let t = if d.norm_squared() > 0.0 {
                    (w.dot(&d) / d.norm_squared()).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                (w - d * t).norm() <= radius
            }
            Shape::EndMill { radius, length } => {
                let (qa, qb, qc) = (d.xy().norm_squared(), -2.0 * w.xy().dot(&d.xy()), w.xy().norm_squared() - radius * radius);
                let (mut t0, mut t1) = (0.0f64, 1.0f64);
                if qa > 0.0 {
                    let disc = qb * qb - 4.0 * qa * qc;
                    if disc < 0.0 {
                        return false;
                    }
                    t0 = t0.max((-qb - disc.sqrt()) / (2.0 * qa));
                    t1 = t1.min((-qb + disc.sqrt()) / (2.0 * qa));
                } else if qc > 0.0 {
                    return false;
                }
                // 0 ≤ w_z − t d_z ≤ length.
                if d[2] != 0.0 {
                    let (u0, u1) = ((w[2] - length) / d[2], w[2] / d[2]);
                    t0 = t0.max(u0.min(u1));
                    t1 = t1.min(u0.max(u1));
                } else if !(0.0..=length).contains(&w[2]) {
                    return false;
                }
                t0 <= t1
            }
        }
    }

    /// Every voxel: emptied exactly when some pose along the path covers its centre.
    fn check_against_brute_force(shape: Shape, path: &[Vector3<f64>]) {
        let mut g = full(0.4e-3);
        let mut removed = [0; MATERIALS];
        sweep(&mut g, &shape, None, &path[0], &mut removed);
        for w in path.windows(2) {
            sweep(&mut g, &shape, Some(&w[0]), &w[1], &mut removed);
        }
        let spec = *g.spec();
        let mut mismatches = 0;
        for i in 0..spec.dims[0] {
            for j in 0..spec.dims[1] {
                for k in 0..spec.dims[2] {
                    let c = spec.centre(i, j, k);
                    let covered = path.windows(2).any(|w| swept(&shape, &w[0], &w[1], &c));
                    if covered != (g.get(i as isize, j as isize, k as isize) == 0) {
                        mismatches += 1;
                    }
                }
            }
        }
        assert_eq!(mismatches, 0, "{shape:?}");
        assert_eq!(removed[1], g.count(crate::workpiece::material::Material::Empty));
    }

    #[test]
    fn the_sweep_empties_exactly_the_covered_voxels() {
        let path = [
            Vector3::new(0.002, 0.003, 0.0061),
            Vector3::new(0.0071, 0.0052, 0.0049),
            Vector3::new(0.0065, 0.0079, 0.0081),
            Vector3::new(0.0031, 0.0061, 0.0023),
        ];
        check_against_brute_force(Shape::EndMill { radius: 0.0017, length: 0.003 }, &path);
        check_against_brute_force(Shape::Ball { radius: 0.0019 }, &path);
    }

    #[test]
    fn bad_cutters_are_named() {
        let bad = CutterConfig::EndMill { diameter_m: 0.05, flute_length_m: 0.01, flutes: 2 };
        assert!(bad.validate().unwrap_err().starts_with("cutting.cutter.diameter_m"));
        let bad = CutterConfig::EndMill { diameter_m: 0.005, flute_length_m: 0.0, flutes: 2 };
        assert!(bad.validate().unwrap_err().starts_with("cutting.cutter.flute_length_m"));
        let bad = CutterConfig::Ball { diameter_m: 0.005, flutes: 0 };
        assert!(bad.validate().unwrap_err().starts_with("cutting.cutter.flutes"));
        assert!(CutterConfig::THESIS.validate().is_ok());
    }
}
