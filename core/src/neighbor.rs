//! Linked-cell neighbor search with a Verlet skin, correct across periodic boundaries.
//!
//! The list holds every pair `(i, j)`, `i < j`, whose surfaces are closer than the largest
//! interaction gap any active law declares plus the skin. It is rebuilt when the largest
//! particle displacement since the last build exceeds half the skin (or, with moving walls,
//! when particle plus wall displacement exceeds the skin). Pairs are sorted, so the per-contact
//! history is carried over a rebuild by a merge, and the per-particle force sums run in a fixed
//! order whatever the thread count.

use crate::domain::Domain;
use crate::math::Vec3;
use crate::particles::{Particles, NO_CLUMP};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// A linked-cell grid over the domain.
struct CellGrid {
    n: [usize; 3],
    size: Vec3,
    lo: Vec3,
    /// For each cell, the start of its particles in `sorted`; one extra entry at the end.
    start: Vec<u32>,
    sorted: Vec<u32>,
}

impl CellGrid {
    fn new(domain: &Domain, particles: &Particles, min_cell: f64) -> Self {
        // Non-periodic axes: cover the particles' extent only.
        let mut lo = domain.lo;
        let mut hi = domain.hi;
        for a in 0..3 {
            if !domain.periodic[a] {
                lo[a] = f64::INFINITY;
                hi[a] = f64::NEG_INFINITY;
                for p in &particles.position {
                    lo[a] = lo[a].min(p[a]);
                    hi[a] = hi[a].max(p[a]);
                }
                if lo[a] > hi[a] {
                    lo[a] = 0.0;
                    hi[a] = 0.0;
                }
            }
        }
        // Keep the cell count near the particle count (coarser cells for sparse scenes).
        let target = 2 * particles.len() + 64;
        let mut cell = min_cell;
        let mut n = [1usize; 3];
        let mut size = Vec3::zeros();
        loop {
            for a in 0..3 {
                let l = (hi[a] - lo[a]).max(cell);
                n[a] = ((l / cell).floor() as usize).max(1);
                size[a] = l / n[a] as f64;
            }
            if n[0] * n[1] * n[2] <= target.max(27) {
                break;
            }
            cell *= 1.5;
        }
        let ncell = n[0] * n[1] * n[2];
        let mut grid = CellGrid { n, size, lo, start: vec![0; ncell + 1], sorted: vec![0; particles.len()] };
        let cells: Vec<u32> = particles.position.iter().map(|p| grid.cell_of(p) as u32).collect();
        for &c in &cells {
            grid.start[c as usize + 1] += 1;
        }
        for c in 0..ncell {
            grid.start[c + 1] += grid.start[c];
        }
        let mut fill = grid.start.clone();
        for (i, &c) in cells.iter().enumerate() {
            grid.sorted[fill[c as usize] as usize] = i as u32;
            fill[c as usize] += 1;
        }
        grid
    }

    #[inline]
    fn coord(&self, p: &Vec3) -> [usize; 3] {
        let mut c = [0usize; 3];
        for a in 0..3 {
            let x = ((p[a] - self.lo[a]) / self.size[a]).floor();
            c[a] = if x < 0.0 { 0 } else { (x as usize).min(self.n[a] - 1) };
        }
        c
    }
    #[inline]
    fn cell_of(&self, p: &Vec3) -> usize {
        let c = self.coord(p);
        (c[2] * self.n[1] + c[1]) * self.n[0] + c[0]
    }

    /// The distinct cells of the 27-cell stencil around `c`.
    fn stencil(&self, c: [usize; 3], periodic: [bool; 3], out: &mut Vec<usize>) {
        out.clear();
        let mut ranges: [Vec<usize>; 3] = Default::default();
        for a in 0..3 {
            let n = self.n[a] as isize;
            for d in -1isize..=1 {
                let x = c[a] as isize + d;
                let x = if periodic[a] {
                    x.rem_euclid(n)
                } else if x < 0 || x >= n {
                    continue;
                } else {
                    x
                } as usize;
                if !ranges[a].contains(&x) {
                    ranges[a].push(x);
                }
            }
        }
        for &z in &ranges[2] {
            for &y in &ranges[1] {
                for &x in &ranges[0] {
                    out.push((z * self.n[1] + y) * self.n[0] + x);
                }
            }
        }
    }
}

/// Particles per parallel work item of a rebuild.
const REBUILD_CHUNK: usize = 256;

/// The Verlet list of particle pairs with their per-contact history.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct PairList {
    /// Sorted pairs `(i, j)`, `i < j`.
    pub pairs: Vec<[u32; 2]>,
    /// History slots per pair (the largest any model needs).
    pub stride: usize,
    /// `pairs.len() * stride` history values.
    pub history: Vec<f64>,
    /// Per-particle index into `entries` (CSR); `entries` holds `2 * pair + side` (side 0 = i).
    /// Built only where the per-particle gather of several threads needs it
    /// ([`PairList::build_index`]); empty otherwise.
    pub offsets: Vec<u32>,
    pub entries: Vec<u32>,
}

impl PairList {
    /// Rebuilds the list for particles whose surfaces are within `gap + skin`, keeping the
    /// history of pairs that persist; with the per-particle index if `with_index`.
    pub fn rebuild(&mut self, domain: &Domain, particles: &Particles, gap: f64, skin: f64, stride: usize, with_index: bool) {
        let r_max = particles.max_radius();
        let reach = gap + skin;
        let grid = CellGrid::new(domain, particles, 2.0 * r_max + reach);
        let periodic = domain.periodic;
        let pos = &particles.position;
        let rad = &particles.radius;
        let clump = &particles.clump;
        let fixed = &particles.fixed;
        // Work items of REBUILD_CHUNK particles, each listing its pairs in order: the list is
        // their concatenation (no vector per particle, whose headers and allocations would cost
        // more than the pairs themselves).
        let n = particles.len();
        let chunks: Vec<Vec<[u32; 2]>> = (0..n.div_ceil(REBUILD_CHUNK))
            .into_par_iter()
            .map_init(
                || (Vec::new(), Vec::new()),
                |(stencil, found): &mut (Vec<usize>, Vec<u32>), c| {
                    let mut out = Vec::new();
                    for i in c * REBUILD_CHUNK..((c + 1) * REBUILD_CHUNK).min(n) {
                        found.clear();
                        grid.stencil(grid.coord(&pos[i]), periodic, stencil);
                        for &cell in stencil.iter() {
                            for &j in &grid.sorted[grid.start[cell] as usize..grid.start[cell + 1] as usize] {
                                let j = j as usize;
                                if j <= i || (clump[i] != NO_CLUMP && clump[i] == clump[j]) || (fixed[i] && fixed[j]) {
                                    continue;
                                }
                                let d = domain.minimum_image(pos[i] - pos[j]);
                                let cut = rad[i] + rad[j] + reach;
                                if d.norm_squared() < cut * cut {
                                    found.push(j as u32);
                                }
                            }
                        }
                        found.sort_unstable();
                        out.extend(found.iter().map(|&j| [i as u32, j]));
                    }
                    out
                },
            )
            .collect();
        let pairs = chunks.concat();
        drop(chunks);
        // Carry history over by merging the two sorted lists.
        let mut history = vec![0.0; pairs.len() * stride];
        if stride > 0 && self.stride == stride {
            let mut k = 0;
            for (n, p) in pairs.iter().enumerate() {
                while k < self.pairs.len() && self.pairs[k] < *p {
                    k += 1;
                }
                if k < self.pairs.len() && self.pairs[k] == *p {
                    history[n * stride..(n + 1) * stride].copy_from_slice(&self.history[k * stride..(k + 1) * stride]);
                }
            }
        }
        // The old list is not needed past the merge: free it before the index is built.
        *self = PairList { pairs, stride, history, offsets: Vec::new(), entries: Vec::new() };
        if with_index {
            self.build_index(particles.len());
        }
    }

    /// Builds the per-particle index (`offsets`, `entries`) of `n` particles, in pair order.
    pub fn build_index(&mut self, n: usize) {
        let mut offsets = vec![0u32; n + 1];
        for p in &self.pairs {
            offsets[p[0] as usize + 1] += 1;
            offsets[p[1] as usize + 1] += 1;
        }
        for i in 0..n {
            offsets[i + 1] += offsets[i];
        }
        let mut fill = offsets.clone();
        let mut entries = vec![0u32; 2 * self.pairs.len()];
        for (k, p) in self.pairs.iter().enumerate() {
            for side in 0..2 {
                let i = p[side] as usize;
                entries[fill[i] as usize] = 2 * k as u32 + side as u32;
                fill[i] += 1;
            }
        }
        self.offsets = offsets;
        self.entries = entries;
    }

    /// Whether the per-particle index is built for these `n` particles.
    pub fn has_index(&self, n: usize) -> bool {
        self.offsets.len() == n + 1 && self.entries.len() == 2 * self.pairs.len()
    }

    pub fn len(&self) -> usize {
        self.pairs.len()
    }
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }
    /// The history of the pair `(i, j)`, if listed.
    pub fn history_of(&self, i: usize, j: usize) -> Option<&[f64]> {
        let key = if i < j { [i as u32, j as u32] } else { [j as u32, i as u32] };
        self.pairs.binary_search(&key).ok().map(|n| &self.history[n * self.stride..(n + 1) * self.stride])
    }
}
