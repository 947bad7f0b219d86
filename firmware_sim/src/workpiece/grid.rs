//! The material grid: one byte per voxel over the workpiece's box, axis-aligned with the base
//! frame (a workpiece's rotation is applied when it is voxelised, so the cutter's axis, the
//! arm's z, is always the grid's k axis). Voxel (i, j, k) is the cube
//! [o + (i, j, k) h, o + (i + 1, j + 1, k + 1) h]; its material holds for the whole cube.
//!
//! Layout: index (i·ny + j)·nz + k, so a column along z is contiguous (the cutter's axis).
//! Every 8³ block has a changed bit, for a viewer that re-meshes only what was cut.

use super::material::{Material, MATERIALS};
use nalgebra::Vector3;

/// The most memory a grid may take (voxels and change bits), bytes: 64 MiB.
pub const MEMORY_BUDGET_BYTES: usize = 64 << 20;
/// Voxel edge, m: 0.2 mm by default, 0.05–1 mm allowed.
pub const VOXEL_DEFAULT_M: f64 = 0.2e-3;
pub const VOXEL_MIN_M: f64 = 0.05e-3;
pub const VOXEL_MAX_M: f64 = 1e-3;
/// Edge of a change-tracking block, voxels.
pub const BLOCK: usize = knee_hal::WORKPIECE_BLOCK;

/// Where a grid lies and how fine it is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridSpec {
    /// The box's lowest corner in the base frame, m.
    pub origin_m: [f64; 3],
    pub voxel_m: f64,
    /// Voxels along x, y, z.
    pub dims: [usize; 3],
}

impl GridSpec {
    /// The grid of `voxel_m` voxels covering the box [lo, hi] (base frame, m), its lowest
    /// corner at `lo`. Errors name `field` (the voxel size's field) when the voxel size is out
    /// of range, and give the memory it would need and the fix when it is over the budget.
    pub fn covering(lo: &Vector3<f64>, hi: &Vector3<f64>, voxel_m: f64, field: &str) -> Result<GridSpec, String> {
        if !(voxel_m.is_finite() && (VOXEL_MIN_M..=VOXEL_MAX_M).contains(&voxel_m)) {
            return Err(format!("{field} = {voxel_m}: the voxel size must be between {VOXEL_MIN_M} and {VOXEL_MAX_M} m (0.05–1 mm)"));
        }
        let voxels =
            voxels_covering(lo, hi, voxel_m).ok_or_else(|| format!("{field}: the workpiece's box [{lo:?}, {hi:?}] m is not a finite, non-empty box"))?;
        let dims = voxels;
        let spec = GridSpec { origin_m: [lo[0], lo[1], lo[2]], voxel_m, dims };
        let bytes = spec.bytes();
        if bytes > MEMORY_BUDGET_BYTES as u128 {
            let fits = finest_voxel_within_budget(lo, hi);
            let fix = match fits {
                Some(h) if h <= VOXEL_MAX_M => format!("use {field} ≥ {:.3} mm, or a smaller workpiece", h * 1e3),
                _ => "use a smaller workpiece".to_string(),
            };
            return Err(format!(
                "{field} = {voxel_m}: the workpiece's grid of {} × {} × {} voxels needs {:.1} MB, over the {} MiB budget; {fix}",
                dims[0],
                dims[1],
                dims[2],
                bytes as f64 / 1e6,
                MEMORY_BUDGET_BYTES >> 20
            ));
        }
        Ok(spec)
    }

    /// The grid of `voxel_m` voxels over [lo, hi] with no check of the voxel size or the
    /// budget: what it would take, for a host that reports it (None unless the box is finite
    /// and non-empty).
    pub fn over(lo: &Vector3<f64>, hi: &Vector3<f64>, voxel_m: f64) -> Option<GridSpec> {
        if !(voxel_m.is_finite() && voxel_m > 0.0) {
            return None;
        }
        Some(GridSpec { origin_m: [lo[0], lo[1], lo[2]], voxel_m, dims: voxels_covering(lo, hi, voxel_m)? })
    }

    pub fn voxel_count(&self) -> u128 {
        self.dims.iter().map(|&n| n as u128).product()
    }

    /// The memory the grid takes: a byte per voxel and a bit per block, bytes.
    pub fn bytes(&self) -> u128 {
        let blocks: u128 = self.dims.iter().map(|&n| n.div_ceil(BLOCK) as u128).product();
        self.voxel_count() + blocks.div_ceil(64) * 8
    }

    /// The centre of voxel (i, j, k), base frame, m.
    pub fn centre(&self, i: usize, j: usize, k: usize) -> Vector3<f64> {
        let h = self.voxel_m;
        Vector3::new(self.origin_m[0] + (i as f64 + 0.5) * h, self.origin_m[1] + (j as f64 + 0.5) * h, self.origin_m[2] + (k as f64 + 0.5) * h)
    }

    /// The box's highest corner, m.
    pub fn upper_m(&self) -> Vector3<f64> {
        Vector3::from_fn(|a, _| self.origin_m[a] + self.dims[a] as f64 * self.voxel_m)
    }
}

/// Voxels along each axis covering [lo, hi]; None unless finite and non-empty.
fn voxels_covering(lo: &Vector3<f64>, hi: &Vector3<f64>, h: f64) -> Option<[usize; 3]> {
    let mut dims = [0usize; 3];
    for a in 0..3 {
        let n = ((hi[a] - lo[a]) / h - 1e-9).ceil();
        if !(n.is_finite() && (1.0..1e9).contains(&n)) {
            return None;
        }
        dims[a] = n as usize;
    }
    Some(dims)
}

/// The finest voxel (to 1 µm) whose grid over [lo, hi] fits the budget.
pub fn finest_voxel_within_budget(lo: &Vector3<f64>, hi: &Vector3<f64>) -> Option<f64> {
    let volume = (hi - lo).iter().product::<f64>();
    let mut h = (volume / MEMORY_BUDGET_BYTES as f64).cbrt().max(1e-6);
    h = (h * 1e6).floor() / 1e6;
    for _ in 0..10_000 {
        let dims = voxels_covering(lo, hi, h)?;
        let spec = GridSpec { origin_m: [0.0; 3], voxel_m: h, dims };
        if spec.bytes() <= MEMORY_BUDGET_BYTES as u128 {
            return Some(h);
        }
        h += 1e-6;
    }
    None
}

/// The voxels and their change bits.
pub struct Grid {
    spec: GridSpec,
    inv_h: f64,
    data: Vec<u8>,
    /// A bit per 8³ block: set when a voxel in it was cleared since the last take.
    changed: Vec<u64>,
    blocks: [usize; 3],
    /// Voxels of each material now.
    counts: [u64; MATERIALS],
}

impl Grid {
    /// A grid whose voxel at centre p holds `material(p)` (a material code). Every byte is
    /// written here, so the memory is touched before the first tick.
    pub fn filled(spec: GridSpec, material: impl FnMut(&Vector3<f64>) -> u8) -> Grid {
        Grid::filled_by_blocks(spec, |_, _| None, material)
    }

    /// As [`Grid::filled`], asking `uniform(centre, radius)` first for each 8³ block (its
    /// centre and the radius of the ball that holds it): a material code when the whole block
    /// holds it, which spares evaluating `material` at each of its voxels.
    pub fn filled_by_blocks(spec: GridSpec, mut uniform: impl FnMut(&Vector3<f64>, f64) -> Option<u8>, mut material: impl FnMut(&Vector3<f64>) -> u8) -> Grid {
        let [nx, ny, nz] = spec.dims;
        let h = spec.voxel_m;
        let mut data = vec![0u8; spec.voxel_count() as usize];
        for bi in (0..nx).step_by(BLOCK) {
            for bj in (0..ny).step_by(BLOCK) {
                for bk in (0..nz).step_by(BLOCK) {
                    let end = [(bi + BLOCK).min(nx), (bj + BLOCK).min(ny), (bk + BLOCK).min(nz)];
                    let lo = spec.centre(bi, bj, bk) - Vector3::repeat(0.5 * h);
                    let hi = spec.centre(end[0] - 1, end[1] - 1, end[2] - 1) + Vector3::repeat(0.5 * h);
                    let whole = uniform(&((lo + hi) * 0.5), (hi - lo).norm() * 0.5);
                    for i in bi..end[0] {
                        for j in bj..end[1] {
                            let base = (i * ny + j) * nz;
                            for k in bk..end[2] {
                                // Every byte written, zeros too: the pages are touched now.
                                data[base + k] = whole.unwrap_or_else(|| material(&spec.centre(i, j, k)));
                            }
                        }
                    }
                }
            }
        }
        Grid::from_data(spec, data).expect("material() returns material codes")
    }

    /// A grid from voxels made elsewhere (the host's voxelisation of a closed mesh), `bytes`
    /// in this module's layout, each a [`Material`] code. Errors name what is wrong.
    pub fn from_bytes(spec: GridSpec, bytes: Vec<u8>) -> Result<Grid, String> {
        if spec.bytes() > MEMORY_BUDGET_BYTES as u128 {
            return Err(format!(
                "workpiece voxels: {:.1} MB, over the {} MiB budget; voxelise coarser or a smaller box",
                spec.bytes() as f64 / 1e6,
                MEMORY_BUDGET_BYTES >> 20
            ));
        }
        if bytes.len() as u128 != spec.voxel_count() {
            return Err(format!("workpiece voxels: {} bytes for a {:?} grid of {} voxels", bytes.len(), spec.dims, spec.voxel_count()));
        }
        let mut grid = Grid::from_data(spec, bytes)?;
        // The bytes were written by their maker; read every page once more so none is first
        // faulted in by a tick.
        let mut sum = 0u8;
        for page in grid.data.chunks(4096) {
            sum = sum.wrapping_add(page[0]);
        }
        std::hint::black_box(sum);
        grid.changed.fill(0);
        Ok(grid)
    }

    fn from_data(spec: GridSpec, data: Vec<u8>) -> Result<Grid, String> {
        let mut counts = [0u64; MATERIALS];
        for &b in &data {
            match counts.get_mut(b as usize) {
                Some(c) => *c += 1,
                None => return Err(format!("workpiece voxels: material code {b} is not one of 0 (empty), 1 (foam), 2 (cortical), 3 (cancellous)")),
            }
        }
        let blocks = spec.dims.map(|n| n.div_ceil(BLOCK));
        let words = (blocks[0] * blocks[1] * blocks[2]).div_ceil(64);
        Ok(Grid { inv_h: 1.0 / spec.voxel_m, spec, data, changed: vec![0u64; words], blocks, counts })
    }

    pub fn spec(&self) -> &GridSpec {
        &self.spec
    }

    /// The voxels, in this module's layout.
    pub fn bytes(&self) -> &[u8] {
        &self.data
    }

    /// Voxels of `m` now.
    pub fn count(&self, m: Material) -> u64 {
        self.counts[m as usize]
    }

    /// The volume of `m` now, m³.
    pub fn volume_m3(&self, m: Material) -> f64 {
        self.counts[m as usize] as f64 * self.spec.voxel_m.powi(3)
    }

    /// The material code at (i, j, k); empty outside the grid.
    #[inline]
    pub fn get(&self, i: isize, j: isize, k: isize) -> u8 {
        let [nx, ny, nz] = self.spec.dims;
        if i < 0 || j < 0 || k < 0 || i as usize >= nx || j as usize >= ny || k as usize >= nz {
            return 0;
        }
        self.data[(i as usize * ny + j as usize) * nz + k as usize]
    }

    /// The index (i, j) of the column holding the horizontal point (x, y), and the point's
    /// position in it measured from the first column's centre, in voxels (fractional).
    #[inline]
    fn column_coords(&self, x: f64, y: f64) -> (f64, f64) {
        ((x - self.spec.origin_m[0]) * self.inv_h - 0.5, (y - self.spec.origin_m[1]) * self.inv_h - 0.5)
    }

    /// Voxel index range [lo, hi] along z whose centres lie in [z0, z1] (clamped to the
    /// grid); None when empty.
    #[inline]
    pub fn k_range(&self, z0: f64, z1: f64) -> Option<(usize, usize)> {
        self.index_range(2, z0, z1)
    }

    /// Index range [lo, hi] along `axis` (0 x, 1 y, 2 z) whose centres lie in [a0, a1].
    #[inline]
    pub fn index_range(&self, axis: usize, a0: f64, a1: f64) -> Option<(usize, usize)> {
        let o = self.spec.origin_m[axis];
        let lo = ceil((a0 - o) * self.inv_h - 0.5).max(0);
        let hi = floor((a1 - o) * self.inv_h - 0.5).min(self.spec.dims[axis] as isize - 1);
        if lo > hi {
            None
        } else {
            Some((lo as usize, hi as usize))
        }
    }

    /// The centre coordinate of index `n` along `axis`, m.
    #[inline]
    pub fn centre_coord(&self, axis: usize, n: usize) -> f64 {
        self.spec.origin_m[axis] + (n as f64 + 0.5) * self.spec.voxel_m
    }

    /// Empties voxels k0..=k1 of column (i, j) (in the grid), counting what each held into
    /// `removed`. Returns how many held material.
    #[inline]
    pub fn clear(&mut self, i: usize, j: usize, k0: usize, k1: usize, removed: &mut [u64; MATERIALS]) -> u64 {
        let [_, ny, nz] = self.spec.dims;
        let base = (i * ny + j) * nz;
        let mut n = 0u64;
        let mut first_block = usize::MAX;
        let mut last_block = 0;
        for (k, v) in self.data[base + k0..=base + k1].iter_mut().enumerate() {
            if *v != 0 {
                removed[*v as usize] += 1;
                self.counts[*v as usize] -= 1;
                *v = 0;
                n += 1;
                let b = (k0 + k) / BLOCK;
                first_block = first_block.min(b);
                last_block = b;
            }
        }
        if n > 0 {
            self.counts[0] += n;
            let (bi, bj) = (i / BLOCK, j / BLOCK);
            for bk in first_block..=last_block {
                let b = (bi * self.blocks[1] + bj) * self.blocks[2] + bk;
                self.changed[b / 64] |= 1 << (b % 64);
            }
        }
        n
    }

    /// Calls `f` with the block index (bi, bj, bk) of every 8³ block changed since the last
    /// call (block (bi, bj, bk) holds voxels 8bi..8bi + 8, …), and clears the bits.
    pub fn take_changed_blocks(&mut self, mut f: impl FnMut([usize; 3])) {
        let [_, by, bz] = self.blocks;
        for (w, word) in self.changed.iter_mut().enumerate() {
            let mut bits = *word;
            while bits != 0 {
                let b = w * 64 + bits.trailing_zeros() as usize;
                f([b / (by * bz), (b / bz) % by, b % bz]);
                bits &= bits - 1;
            }
            *word = 0;
        }
    }

    /// Takes up to `out.len()` of the blocks changed since they were last taken, lowest index
    /// first, into `out`, clearing only their bits (the rest wait for the next call: a feed
    /// of bounded samples). Returns how many; allocates nothing.
    pub fn take_changed_blocks_upto(&mut self, out: &mut [[u32; 3]]) -> usize {
        let [_, by, bz] = self.blocks;
        let mut n = 0;
        for (w, word) in self.changed.iter_mut().enumerate() {
            while *word != 0 && n < out.len() {
                let b = w * 64 + word.trailing_zeros() as usize;
                out[n] = [(b / (by * bz)) as u32, ((b / bz) % by) as u32, (b % bz) as u32];
                n += 1;
                *word &= *word - 1;
            }
            if n == out.len() {
                break;
            }
        }
        n
    }

    /// Whether any block changed since its bits were last taken.
    pub fn any_changed(&self) -> bool {
        self.changed.iter().any(|&w| w != 0)
    }

    /// The voxels of block (bi, bj, bk) into `out`, (i, j, k) at (i·8 + j)·8 + k within the
    /// block; those past the grid's end read 0.
    pub fn copy_block(&self, b: [u32; 3], out: &mut [u8; BLOCK * BLOCK * BLOCK]) {
        let [nx, ny, nz] = self.spec.dims;
        let [i0, j0, k0] = [b[0] as usize * BLOCK, b[1] as usize * BLOCK, b[2] as usize * BLOCK];
        out.fill(0);
        let kn = BLOCK.min(nz.saturating_sub(k0));
        for di in 0..BLOCK.min(nx.saturating_sub(i0)) {
            for dj in 0..BLOCK.min(ny.saturating_sub(j0)) {
                let src = ((i0 + di) * ny + j0 + dj) * nz + k0;
                let dst = (di * BLOCK + dj) * BLOCK;
                out[dst..dst + kn].copy_from_slice(&self.data[src..src + kn]);
            }
        }
    }

    /// The voxels of a z extent [z0, z1] (clamped to the grid): whole ones between two ends
    /// that it covers in part. For [`Grid::column_integral_at`].
    #[inline]
    pub fn z_span(&self, z0: f64, z1: f64) -> Option<ZSpan> {
        let nz = self.spec.dims[2];
        let oz = self.spec.origin_m[2];
        let f0 = ((z0 - oz) * self.inv_h).max(0.0);
        let f1 = ((z1 - oz) * self.inv_h).min(nz as f64);
        if f0 >= f1 {
            return None;
        }
        let h = self.spec.voxel_m;
        let k0 = (f0 as usize).min(nz - 1);
        let k1 = ((ceil(f1) as usize).max(1) - 1).min(nz - 1).max(k0);
        if k0 == k1 {
            return Some(ZSpan { k0, k1, len0: (f1 - f0) * h, len1: 0.0, h });
        }
        Some(ZSpan { k0, k1, len0: ((k0 + 1) as f64 - f0) * h, len1: (f1 - k1 as f64) * h, h })
    }

    /// Σ table[material] × (length of each voxel inside the span) down column (i, j), for
    /// two tables at once: the integral along z of a material property, m × its unit.
    /// Outside the grid, 0.
    #[inline]
    pub fn column_sum(&self, i: isize, j: isize, span: &ZSpan, a: &[f64; MATERIALS], b: &[f64; MATERIALS]) -> (f64, f64) {
        let [nx, ny, nz] = self.spec.dims;
        if i < 0 || j < 0 || i as usize >= nx || j as usize >= ny {
            return (0.0, 0.0);
        }
        let col = &self.data[(i as usize * ny + j as usize) * nz..][..nz];
        let (v0, v1) = (col[span.k0] as usize, col[span.k1] as usize);
        let (mut sa, mut sb) = (a[v0] * span.len0 + a[v1] * span.len1, b[v0] * span.len0 + b[v1] * span.len1);
        if span.k1 > span.k0 + 1 && span.k1 - span.k0 <= 16 {
            let (mut ia, mut ib) = (0.0, 0.0);
            for &v in &col[span.k0 + 1..span.k1] {
                ia += a[v as usize];
                ib += b[v as usize];
            }
            sa += ia * span.h;
            sb += ib * span.h;
        } else if span.k1 > span.k0 + 1 {
            // Many whole voxels, by material: counting bytes vectorises; a lookup per byte does not.
            let inner = &col[span.k0 + 1..span.k1];
            let any = inner.iter().filter(|&&v| v != 0).count();
            if any > 0 {
                let foam = inner.iter().filter(|&&v| v == Material::Foam as u8).count();
                let cortical = inner.iter().filter(|&&v| v == Material::Cortical as u8).count();
                let counts = [0, foam, cortical, any - foam - cortical];
                for m in 1..MATERIALS {
                    sa += a[m] * counts[m] as f64 * span.h;
                    sb += b[m] * counts[m] as f64 * span.h;
                }
            }
        }
        (sa, sb)
    }

    /// [`Grid::column_sum`] over [z0, z1].
    pub fn column_integral(&self, i: isize, j: isize, z0: f64, z1: f64, a: &[f64; MATERIALS], b: &[f64; MATERIALS]) -> (f64, f64) {
        self.z_span(z0, z1).map_or((0.0, 0.0), |span| self.column_sum(i, j, &span, a, b))
    }

    /// The bilinear interpolation between the four columns around the horizontal point
    /// (x, y) of their [`Grid::column_sum`]s over `span`.
    #[inline]
    pub fn column_integral_at(&self, x: f64, y: f64, span: &ZSpan, a: &[f64; MATERIALS], b: &[f64; MATERIALS]) -> (f64, f64) {
        let (fx, fy) = self.column_coords(x, y);
        let (i0, j0) = (floor(fx), floor(fy));
        let (tx, ty) = (fx - i0 as f64, fy - j0 as f64);
        let mut sa = 0.0;
        let mut sb = 0.0;
        for (di, wx) in [(0, 1.0 - tx), (1, tx)] {
            for (dj, wy) in [(0, 1.0 - ty), (1, ty)] {
                let w = wx * wy;
                if w > 0.0 {
                    let (ca, cb) = self.column_sum(i0 + di, j0 + dj, span, a, b);
                    sa += w * ca;
                    sb += w * cb;
                }
            }
        }
        (sa, sb)
    }

    /// Σ w · (trilinear interpolation of `a`, `b`) over points (x, y, w) all at height z: the
    /// height's two layers and weights found once.
    #[inline]
    pub fn sample_layer(&self, z: f64, points: impl Iterator<Item = (f64, f64, f64)>, a: &[f64; MATERIALS], b: &[f64; MATERIALS]) -> (f64, f64) {
        let o = &self.spec.origin_m;
        let fz = (z - o[2]) * self.inv_h - 0.5;
        let k0 = floor(fz);
        let tz = fz - k0 as f64;
        let [nx, ny, nz] = self.spec.dims.map(|n| n as isize);
        if k0 < -1 || k0 >= nz {
            return (0.0, 0.0);
        }
        let (mut sa, mut sb) = (0.0, 0.0);
        let (si, sj) = ((ny * nz) as usize, nz as usize);
        for (x, y, weight) in points {
            let (fx, fy) = self.column_coords(x, y);
            let (i0, j0) = (floor(fx), floor(fy));
            if i0 < -1 || j0 < -1 || i0 >= nx || j0 >= ny {
                continue;
            }
            let (tx, ty) = (fx - i0 as f64, fy - j0 as f64);
            let inside = i0 >= 0 && j0 >= 0 && k0 >= 0 && i0 + 1 < nx && j0 + 1 < ny && k0 + 1 < nz;
            let base = if inside { ((i0 * ny + j0) * nz + k0) as usize } else { 0 };
            for (di, wx) in [(0, 1.0 - tx), (1, tx)] {
                for (dj, wy) in [(0, 1.0 - ty), (1, ty)] {
                    for (dk, wz) in [(0, 1.0 - tz), (1, tz)] {
                        let v = if inside {
                            self.data[base + di * si + dj * sj + dk]
                        } else {
                            self.get(i0 + di as isize, j0 + dj as isize, k0 + dk as isize)
                        } as usize;
                        if v != 0 {
                            let w = weight * wx * wy * wz;
                            sa += w * a[v];
                            sb += w * b[v];
                        }
                    }
                }
            }
        }
        (sa, sb)
    }

    /// The trilinear interpolation between the eight voxel centres around p of two material
    /// properties (`a`, `b` by material code); outside the grid, empty.
    #[inline]
    pub fn sample(&self, p: &Vector3<f64>, a: &[f64; MATERIALS], b: &[f64; MATERIALS]) -> (f64, f64) {
        let o = &self.spec.origin_m;
        let f = [(p[0] - o[0]) * self.inv_h - 0.5, (p[1] - o[1]) * self.inv_h - 0.5, (p[2] - o[2]) * self.inv_h - 0.5];
        let (i0, j0, k0) = (floor(f[0]), floor(f[1]), floor(f[2]));
        let t = [f[0] - i0 as f64, f[1] - j0 as f64, f[2] - k0 as f64];
        let [nx, ny, nz] = self.spec.dims.map(|n| n as isize);
        if i0 < -1 || j0 < -1 || k0 < -1 || i0 >= nx || j0 >= ny || k0 >= nz {
            return (0.0, 0.0);
        }
        let inside = i0 >= 0 && j0 >= 0 && k0 >= 0 && i0 + 1 < nx && j0 + 1 < ny && k0 + 1 < nz;
        let base = if inside { ((i0 * ny + j0) * nz + k0) as usize } else { 0 };
        let (si, sj) = ((ny * nz) as usize, nz as usize);
        let (mut sa, mut sb) = (0.0, 0.0);
        for (di, wx) in [(0, 1.0 - t[0]), (1, t[0])] {
            for (dj, wy) in [(0, 1.0 - t[1]), (1, t[1])] {
                for (dk, wz) in [(0, 1.0 - t[2]), (1, t[2])] {
                    let v = if inside {
                        self.data[base + di * si + dj * sj + dk]
                    } else {
                        self.get(i0 + di as isize, j0 + dj as isize, k0 + dk as isize)
                    } as usize;
                    if v != 0 {
                        let w = wx * wy * wz;
                        sa += w * a[v];
                        sb += w * b[v];
                    }
                }
            }
        }
        (sa, sb)
    }
}

/// The floor of x as an index, without a libm call (a cast saturates far outside the grid).
#[inline]
fn floor(x: f64) -> isize {
    let t = x as isize;
    if (t as f64) > x {
        t - 1
    } else {
        t
    }
}

#[inline]
fn ceil(x: f64) -> isize {
    -floor(-x)
}

/// The voxels of a z extent: `k0` and `k1` in part (`len0`, `len1`, m), those between whole.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ZSpan {
    k0: usize,
    k1: usize,
    len0: f64,
    len1: f64,
    h: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    const ONES: [f64; MATERIALS] = [0.0, 1.0, 1.0, 1.0];

    fn block(h: f64, size: [f64; 3]) -> Grid {
        let spec = GridSpec::covering(&Vector3::zeros(), &Vector3::from(size), h, "voxel_m").unwrap();
        Grid::filled(spec, |p| if p[2] < size[2] * 0.5 { 1 } else { 0 })
    }

    #[test]
    fn the_thesis_sized_box_fits_the_budget_and_a_finer_one_is_refused_with_the_fix() {
        let hi = Vector3::new(0.08, 0.08, 0.06);
        let spec = GridSpec::covering(&Vector3::zeros(), &hi, 0.2e-3, "cutting.voxel_m").unwrap();
        assert_eq!(spec.dims, [400, 400, 300]);
        assert!(spec.bytes() <= MEMORY_BUDGET_BYTES as u128, "{}", spec.bytes());
        let e = GridSpec::covering(&Vector3::zeros(), &hi, 0.1e-3, "cutting.voxel_m").unwrap_err();
        assert!(e.starts_with("cutting.voxel_m = 0.0001: "), "{e}");
        assert!(e.contains("800 × 800 × 600") && e.contains("384.1 MB") && e.contains("64 MiB"), "{e}");
        // The fix it names fits.
        let fits: f64 = e.split("≥ ").nth(1).unwrap().split(' ').next().unwrap().parse().unwrap();
        assert!(GridSpec::covering(&Vector3::zeros(), &hi, fits * 1e-3, "v").is_ok(), "{e}");
        for bad in [0.04e-3, 1.1e-3, f64::NAN] {
            let e = GridSpec::covering(&Vector3::zeros(), &hi, bad, "cutting.voxel_m").unwrap_err();
            assert!(e.starts_with("cutting.voxel_m") && e.contains("0.05–1 mm"), "{e}");
        }
    }

    #[test]
    fn column_integrals_are_exact_on_whole_and_part_voxels() {
        let g = block(0.5e-3, [2e-3, 2e-3, 4e-3]); // material below z = 2 mm
        let (a, _) = g.column_integral(1, 1, 0.0, 4e-3, &ONES, &ONES);
        assert!((a - 2e-3).abs() < 1e-15, "{a}");
        let (a, _) = g.column_integral(1, 1, 1.7e-3, 3e-3, &ONES, &ONES);
        assert!((a - 0.3e-3).abs() < 1e-15, "{a}");
        let (a, _) = g.column_integral(1, 1, 0.1e-3, 0.3e-3, &ONES, &ONES);
        assert!((a - 0.2e-3).abs() < 1e-15, "{a}");
        assert_eq!(g.column_integral(-1, 1, 0.0, 4e-3, &ONES, &ONES), (0.0, 0.0));
        // The interpolated field is half full at the material's face.
        let (s, _) = g.sample(&Vector3::new(1e-3, 1e-3, 2e-3), &ONES, &ONES);
        assert!((s - 0.5).abs() < 1e-12, "{s}");
    }

    #[test]
    fn clearing_counts_what_was_removed_and_marks_its_blocks() {
        let mut g = block(0.5e-3, [8e-3, 8e-3, 8e-3]);
        let before = g.count(Material::Foam);
        let mut removed = [0; MATERIALS];
        assert_eq!(g.clear(3, 3, 0, 15, &mut removed), 8);
        assert_eq!(removed[1], 8);
        assert_eq!(g.count(Material::Foam), before - 8);
        let mut blocks = vec![];
        g.take_changed_blocks(|b| blocks.push(b));
        assert_eq!(blocks, vec![[0, 0, 0]]);
        g.take_changed_blocks(|_| panic!("taken"));
        let e = Grid::from_bytes(*g.spec(), vec![7; g.bytes().len()]).err().unwrap();
        assert!(e.contains("material code 7"), "{e}");
        assert!(Grid::from_bytes(*g.spec(), vec![0; 3]).err().unwrap().contains("3 bytes"));
        let copy = Grid::from_bytes(*g.spec(), g.bytes().to_vec()).unwrap();
        assert_eq!(copy.count(Material::Foam), g.count(Material::Foam));
    }

    #[test]
    fn changed_blocks_are_taken_a_few_at_a_time_with_their_voxels() {
        let mut g = block(0.2e-3, [6e-3, 6e-3, 4e-3]);
        let mut removed = [0u64; MATERIALS];
        for i in [0, 9, 17, 25] {
            g.clear(i, 3, 0, 19, &mut removed);
        }
        let mut out = [[0u32; 3]; 3];
        let mut all = Vec::new();
        loop {
            let n = g.take_changed_blocks_upto(&mut out);
            all.extend_from_slice(&out[..n]);
            if n < out.len() {
                break;
            }
        }
        assert!(!g.any_changed());
        let mut expected = Vec::new();
        for bi in [0u32, 1, 2, 3] {
            for bk in 0..2u32 {
                expected.push([bi, 0, bk]);
            }
        }
        assert_eq!(all, expected);
        let mut vox = [9u8; 512];
        g.copy_block([1, 0, 0], &mut vox);
        let [_, ny, nz] = g.spec().dims;
        for (n, &v) in vox.iter().enumerate() {
            let (i, j, k) = (8 + n / 64, (n / 8) % 8, n % 8);
            assert_eq!(v, g.bytes()[(i * ny + j) * nz + k], "voxel {i} {j} {k}");
        }
        g.copy_block([3, 3, 2], &mut vox);
        assert!(vox[(7 * 8 + 7) * 8 + 7] == 0, "past the grid's end reads 0");
    }
}
