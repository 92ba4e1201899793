//! Linked-cell neighbor search with a Verlet skin, correct across periodic boundaries.
//!
//! The list holds every pair `(i, j)`, `i < j`, whose surfaces are closer than the largest
//! interaction gap any active law declares plus the skin. It is rebuilt when the largest
//! particle displacement since the last build exceeds half the skin (or, with moving walls,
//! when particle plus wall displacement exceeds the skin). The history of pairs that persist is
//! carried over a rebuild.
//!
//! The list is stored in the order of its [`PairSchedule`]: groups of pairs such that the groups
//! of one phase touch disjoint particles. Several threads then add each pair's force to both
//! particles' sums directly, group by group, and every particle's sum runs in one fixed order
//! whatever the thread count (the scheme of slab-decomposed DEM codes, without moving a particle
//! in memory).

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

/// Phases of a [`PairSchedule`]: three of index blocks, three of spatial slabs, and the pairs
/// that fit neither.
const PHASES: usize = 7;

/// Particles per index block, about.
const BLOCK_PARTICLES: usize = 2048;

/// The order the pair loop runs the list in, so that several threads may add to the particles'
/// force sums directly and every sum still runs in one order whatever the thread count.
///
/// The particles are labelled twice at each rebuild: by index block (contiguous ranges of
/// about 2,048 particles) and by spatial slab (slabs along the longest axis, each at least as
/// wide as the list's reach, an even number on a periodic axis), so that a pair's two spheres
/// lie in one slab or in two neighbouring ones. A pair goes to the first labelling under which
/// its two spheres share a label or have neighbouring labels; within a labelling, the pairs
/// with one label `k` form a group, and so do the pairs across the boundary of `k` and `k + 1`.
/// The phases, in order: within index blocks, across even block boundaries, across odd ones,
/// then the same for slabs, then the pairs that fit neither (none where the slabs are as wide
/// as the list's reach). The groups of one phase touch disjoint particles and may run in
/// parallel; the phases run one after another; within a group the pairs are sorted by their
/// second (larger) index, then their first ([`pair_key`]). A sweep through a group so reaches
/// each particle first as the larger index, in storage order, where the hardware prefetches
/// it, and its partner, lower in memory, has been touched a moment before; sorted by the
/// smaller index, the partner would be reached ahead of the sweep, a cache miss on a bed
/// larger than the caches.
///
/// Index blocks keep the storage order: where particles that are near in space are near in
/// memory (a bed filled layer by layer), nearly every pair falls in a block phase and the pair
/// loop reads memory almost as it would the plain sorted list. Where the particles have mixed,
/// the slabs take most pairs. Both labellings depend on the particles and the reach, never on
/// the thread count.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct PairSchedule {
    /// Where each group starts in the list; one extra entry, the list's length, at the end.
    group_starts: Vec<u32>,
    /// The groups of each phase: phase `p` holds groups `phase_starts[p]..phase_starts[p + 1]`.
    phase_starts: Vec<u32>,
}

impl PairSchedule {
    /// The phases, each as the range of its groups.
    pub fn phases(&self) -> impl Iterator<Item = std::ops::Range<usize>> + '_ {
        self.phase_starts.windows(2).map(|w| w[0] as usize..w[1] as usize)
    }

    /// The pairs of group `g`, as a range of the list.
    pub fn group(&self, g: usize) -> std::ops::Range<usize> {
        self.group_starts[g] as usize..self.group_starts[g + 1] as usize
    }

    pub fn group_count(&self) -> usize {
        self.group_starts.len().saturating_sub(1)
    }

    /// The groups of the three index-block phases in the order of one sweep over the blocks,
    /// for one thread: for each two blocks `b, b + 1` in turn (`b` even), both blocks, the even
    /// boundary between them, then the odd boundary `b - 1, b` behind it. Each particle's sum
    /// still takes its block's pairs, then its even boundary's, then its odd boundary's, as
    /// phase by phase, so the sums are the same to the bit; but a boundary runs while its
    /// particles are still in cache, where a phase sweeps them all (beyond the caches for a
    /// large bed) once per phase. The phases from [`BLOCK_PHASES`] on follow as usual. `None`
    /// where the phases are not laid out as [`PairList::rebuild`] lays them out.
    pub fn block_sweep(&self) -> Option<Vec<usize>> {
        let tasks = self.block_pair_tasks()?;
        let (blocks, even) = self.block_layout()?;
        let mut sweep = Vec::with_capacity(self.phase_starts[BLOCK_PHASES] as usize);
        for (t, task) in tasks.into_iter().enumerate() {
            let b = 2 * t;
            sweep.extend(task);
            if b > 0 {
                sweep.push(Self::boundary_group(blocks, even, b - 1));
            }
        }
        Some(sweep)
    }

    /// The groups of the first two index-block phases as tasks for several threads: for each
    /// two blocks `b, b + 1` in turn (`b` even), both blocks, then the even boundary between
    /// them. The tasks touch disjoint particles, so they run in parallel, and each particle's
    /// sum takes its block's pairs and then its even boundary's, as phase by phase; the odd
    /// boundaries (phase 2) follow as a phase of their own. One barrier and one pass over the
    /// particles fewer than the two phases, and each boundary runs while its two blocks are in
    /// cache. `None` where the phases are not laid out as [`PairList::rebuild`] lays them out.
    pub fn block_pair_tasks(&self) -> Option<Vec<Vec<usize>>> {
        let (blocks, even) = self.block_layout()?;
        Some((0..blocks).step_by(2).map(|b| if b + 1 < blocks { vec![b, b + 1, Self::boundary_group(blocks, even, b)] } else { vec![b] }).collect())
    }

    /// The number of index blocks and of even block boundaries, where the phases are laid out
    /// as [`PairList::rebuild`] lays them out.
    fn block_layout(&self) -> Option<(usize, usize)> {
        let phase_len = |p: usize| self.phase_starts.get(p + 1).zip(self.phase_starts.get(p)).map(|(b, a)| b.saturating_sub(*a) as usize);
        let blocks = phase_len(0)?;
        let boundaries = blocks.saturating_sub(1);
        let even = boundaries.div_ceil(2);
        if self.phase_starts.len() != PHASES + 1 || self.phase_starts[0] != 0 || phase_len(1)? != even || phase_len(2)? != boundaries - even {
            return None;
        }
        Some((blocks, even))
    }

    /// The group of the boundary between blocks `s` and `s + 1`.
    fn boundary_group(blocks: usize, even: usize, s: usize) -> usize {
        if s & 1 == 0 {
            blocks + s / 2
        } else {
            blocks + even + s / 2
        }
    }
}

/// The phases a [`PairSchedule::block_sweep`] covers: those of the index blocks.
pub const BLOCK_PHASES: usize = 3;

/// `count` labels in a row (in a ring where `ring`), and the groups of pairs they give.
#[derive(Clone, Copy)]
struct Labelling {
    count: usize,
    ring: bool,
}

impl Labelling {
    /// Boundaries pairs may cross: `s` between labels `s` and `s + 1` (mod the count in a ring).
    fn boundaries(&self) -> usize {
        if self.ring && self.count > 2 {
            self.count
        } else {
            self.count - 1
        }
    }

    fn group_count(&self) -> usize {
        self.count + self.boundaries()
    }

    /// The group of a pair of spheres labelled `a` and `b`, if any: `a` itself where they share
    /// it, after the labels the even boundaries and then the odd ones.
    #[inline]
    fn group_of(&self, a: u32, b: u32) -> Option<usize> {
        let (lo, hi) = (a.min(b) as usize, a.max(b) as usize);
        let boundary = if lo == hi {
            return Some(lo);
        } else if hi == lo + 1 {
            lo
        } else if self.ring && lo == 0 && hi == self.count - 1 {
            self.count - 1
        } else {
            return None;
        };
        let even = self.boundaries().div_ceil(2);
        Some(self.count + if boundary % 2 == 0 { boundary / 2 } else { even + boundary / 2 })
    }

    /// The first group of each of the three phases (the last ends at [`Labelling::group_count`]).
    fn phase_starts(&self) -> [usize; 3] {
        let (s, b) = (self.count, self.boundaries());
        [0, s, s + b.div_ceil(2)]
    }
}

/// Slabs along the axis that holds the most, each at least `min_width` wide (an even number
/// on a periodic axis), and each particle's slab.
fn slab_labels(domain: &Domain, particles: &Particles, min_width: f64) -> (Labelling, Vec<u32>) {
    let mut best = (0, 0.0, f64::INFINITY, Labelling { count: 1, ring: false });
    for a in 0..3 {
        let (lo, len) = if domain.periodic[a] {
            (domain.lo[a], domain.hi[a] - domain.lo[a])
        } else {
            let (lo, hi) = particles.position.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| (lo.min(p[a]), hi.max(p[a])));
            (lo, hi - lo)
        };
        let mut count = if len.is_finite() && min_width > 0.0 { (len / min_width).floor().clamp(1.0, 4096.0) as usize } else { 1 };
        if domain.periodic[a] && count > 1 && count % 2 == 1 {
            count -= 1;
        }
        if count > best.3.count {
            best = (a, lo, len / count as f64, Labelling { count, ring: domain.periodic[a] });
        }
    }
    let (axis, lo, width, labelling) = best;
    let last = labelling.count - 1;
    let labels = particles
        .position
        .par_iter()
        .map(|p| {
            let x = ((p[axis] - lo) / width).floor();
            if x >= 0.0 {
                (x as usize).min(last) as u32
            } else {
                0
            }
        })
        .collect();
    (labelling, labels)
}

/// The indices of `pairs` in key order ([`pair_key`]): bucketed by the larger index (a
/// counting sort over the `n` particles), each bucket of a few pairs sorted by the smaller.
fn key_order(pairs: &[[u32; 2]], n: usize) -> Vec<u32> {
    if pairs.iter().any(|p| p[0].max(p[1]) as usize >= n) {
        let mut order: Vec<u32> = (0..pairs.len() as u32).collect();
        order.sort_unstable_by_key(|&k| pair_key(&pairs[k as usize]));
        return order;
    }
    let mut start = vec![0u32; n + 1];
    for p in pairs {
        start[pair_key(p).0 as usize + 1] += 1;
    }
    for i in 0..n {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut order = vec![0u32; pairs.len()];
    for (k, p) in pairs.iter().enumerate() {
        let larger = pair_key(p).0 as usize;
        order[fill[larger] as usize] = k as u32;
        fill[larger] += 1;
    }
    drop(fill);
    for i in 0..n {
        order[start[i] as usize..start[i + 1] as usize].sort_unstable_by_key(|&k| pair_key(&pairs[k as usize]).1);
    }
    order
}

/// The order pairs are listed in: by the larger index, then the smaller (in particle order
/// the larger is the second; in a spatial order, either).
#[inline]
fn pair_key(p: &[u32; 2]) -> (u32, u32) {
    (p[0].max(p[1]), p[0].min(p[1]))
}

/// The particles' slots in the pair loop, by columns: the cells of the neighbor grid are cut
/// into columns along the axis with the fewest cells, each column a few cells across (so one
/// layer of a column holds about two thirds of an index block: the fewer columns, the fewer
/// pairs across them, and a layer's pairs with the next still span two blocks at most; the
/// best of the ratios tried on a bed 2 mm spheres, 200 mm wide), the columns taken row by row,
/// each row in the other direction from the last (the order a DEM code sorts its atoms in,
/// LAMMPS's `atom_modify sort`, with columns so that most pairs fall in one index block or two
/// neighbouring ones). Within a column, cell layer by layer; within a cell, by index. A bed
/// built from a lattice wider than a block holds its layers' neighbours a layer apart in
/// memory, beyond the index blocks, and the pair loop reads them in this order instead.
fn column_order(grid: &CellGrid, n: usize, block_particles: usize) -> Vec<u32> {
    let up = (0..3).rev().min_by_key(|&a| grid.n[a]).unwrap_or(2);
    let [a, b] = match up {
        0 => [1, 2],
        1 => [0, 2],
        _ => [0, 1],
    };
    let per_cell = n as f64 / grid.start.len().saturating_sub(1).max(1) as f64;
    let side = ((block_particles as f64 / 1.5 / per_cell.max(1e-9)).sqrt().floor() as usize).clamp(1, grid.n[a].max(grid.n[b]));
    // Columns as even as the cells allow: column k of m along an axis of c cells holds cells
    // k c / m .. (k + 1) c / m.
    let (columns_a, columns_b) = (grid.n[a].div_ceil(side), grid.n[b].div_ceil(side));
    let span = |k: usize, m: usize, c: usize| k * c / m..(k + 1) * c / m;
    let mut order = Vec::with_capacity(n);
    for row in 0..columns_b {
        for k in 0..columns_a {
            let column = if row & 1 == 0 { k } else { columns_a - 1 - k };
            for cu in 0..grid.n[up] {
                for cb in span(row, columns_b, grid.n[b]) {
                    for ca in span(column, columns_a, grid.n[a]) {
                        let mut c = [0usize; 3];
                        (c[up], c[a], c[b]) = (cu, ca, cb);
                        let cell = (c[2] * grid.n[1] + c[1]) * grid.n[0] + c[0];
                        order.extend_from_slice(&grid.sorted[grid.start[cell] as usize..grid.start[cell + 1] as usize]);
                    }
                }
            }
        }
    }
    order
}

/// Whether `order` holds each of `0..order.len()` once.
fn is_permutation(order: &[u32]) -> bool {
    let mut seen = vec![false; order.len()];
    order.iter().all(|&i| (i as usize) < seen.len() && !std::mem::replace(&mut seen[i as usize], true))
}

/// The particles in column order ([`column_order`]) on a neighbor grid for pairs within
/// `reach` of touching, with index blocks of the list's size.
pub(crate) fn spatial_order(domain: &Domain, particles: &Particles, reach: f64) -> Vec<u32> {
    let grid = CellGrid::new(domain, particles, 2.0 * particles.max_radius() + reach);
    column_order(&grid, particles.len(), BLOCK_PARTICLES)
}

/// The inverse of a permutation of `0..n`.
pub(crate) fn invert(order: &[u32]) -> Vec<u32> {
    let mut inverse = vec![0u32; order.len()];
    for (slot, &i) in order.iter().enumerate() {
        inverse[i as usize] = slot as u32;
    }
    inverse
}

/// How a rebuild lays the list out: index blocks of about `block_particles`, in column slots
/// where `columns` and they hold more pairs in the blocks.
#[derive(Clone, Copy)]
struct Layout {
    block_particles: usize,
    columns: bool,
}

/// The Verlet list of particle pairs with their per-contact history.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct PairList {
    /// Pairs `(i, j)`, `i < j`, in the order of `schedule`.
    pairs: Vec<[u32; 2]>,
    /// History slots per pair (the largest any model needs).
    pub stride: usize,
    /// `pairs.len() * stride` history values.
    pub history: Vec<f64>,
    #[serde(default)]
    schedule: PairSchedule,
    /// The particle in each slot where the pair loop runs in a spatial order ([`column_order`]):
    /// then `pairs` and the schedule hold slots, the pair loop reads its particles' copies in
    /// slot order, and [`PairList::particle_pair`] gives the particles. Empty where the slots are
    /// the particles' indices. A pair's first member is the one with the lower index, in either.
    slots: Vec<u32>,
    /// The slot of each particle (the inverse of `slots`), set by [`PairList::check_schedule`].
    #[serde(skip)]
    slot_of: Vec<u32>,
    /// Whether `schedule` holds for `pairs`, as [`PairList::check_schedule`] last found.
    #[serde(skip)]
    scheduled: bool,
}

impl PairList {
    /// Rebuilds the list for particles whose surfaces are within `gap + skin`, keeping the
    /// history of pairs that persist, in the order of a new [`PairSchedule`].
    pub fn rebuild(&mut self, domain: &Domain, particles: &Particles, gap: f64, skin: f64, stride: usize) {
        self.rebuild_with_blocks(domain, particles, gap, skin, stride, Layout { block_particles: BLOCK_PARTICLES, columns: true })
    }

    /// [`PairList::rebuild`] laid out as `layout` says.
    fn rebuild_with_blocks(&mut self, domain: &Domain, particles: &Particles, gap: f64, skin: f64, stride: usize, layout: Layout) {
        let Layout { block_particles, columns } = layout;
        let r_max = particles.max_radius();
        let reach = gap + skin;
        let cut = 2.0 * r_max + reach;
        let grid = CellGrid::new(domain, particles, cut);
        let periodic = domain.periodic;
        let pos = &particles.position;
        let rad = &particles.radius;
        let clump = &particles.clump;
        let fixed = &particles.fixed;
        let n = particles.len();
        // The old list in particles' indices, then in key order, to merge the history over (its
        // groups are sorted each).
        if !self.slots.is_empty() {
            let slots = std::mem::take(&mut self.slots);
            self.pairs.iter_mut().for_each(|p| *p = [slots[p[0] as usize], slots[p[1] as usize]]);
        }
        let carry = stride > 0 && self.stride == stride && !self.pairs.is_empty();
        let old_order: Vec<u32> = if carry { key_order(&self.pairs, n) } else { Vec::new() };
        // Work items of REBUILD_CHUNK particles, each listing its pairs in order: the list is
        // their concatenation (no vector per particle, whose headers and allocations would cost
        // more than the pairs themselves).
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
                                if j >= i || (clump[i] != NO_CLUMP && clump[i] == clump[j]) || (fixed[i] && fixed[j]) {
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
                        out.extend(found.iter().map(|&j| [j, i as u32]));
                    }
                    out
                },
            )
            .collect();
        let mut sorted = chunks.concat();
        drop(chunks);
        let columns = if columns { column_order(&grid, n, block_particles) } else { (0..n as u32).collect() };
        drop(grid);
        // Each new pair's place in the old list (u32::MAX for a new pair), by a merge in key order.
        let mut source = vec![u32::MAX; if carry { sorted.len() } else { 0 }];
        if carry {
            let mut k = 0;
            for (m, p) in sorted.iter().enumerate() {
                while k < old_order.len() && pair_key(&self.pairs[old_order[k] as usize]) < pair_key(p) {
                    k += 1;
                }
                if k < old_order.len() && self.pairs[old_order[k] as usize] == *p {
                    source[m] = old_order[k];
                }
            }
        }
        drop(old_order);
        // The old pairs are not needed past the merge: freed before the new list is laid out.
        let old_history = std::mem::take(&mut self.history);
        *self = PairList::default();
        let blocks = Labelling { count: n.div_ceil(block_particles.max(1)).max(1), ring: false };
        let block_size = n.div_ceil(blocks.count).max(1);
        let (slabs, mut slab) = slab_labels(domain, particles, cut);
        // The pair loop runs in the column order where it puts a tenth of the pairs or more into
        // the index blocks' phases that the particles' own order leaves out ([`column_order`]).
        // A pair outside them costs about 70 ns more on a bed beyond the caches; the copies in
        // and out of slot order about 30 ns per particle, some 4.5 pairs.
        let slot_of = invert(&columns);
        let near = |a: u32, b: u32| (a as usize / block_size).abs_diff(b as usize / block_size) <= 1;
        let in_blocks_by_index = sorted.iter().filter(|p| near(p[0], p[1])).count();
        let in_blocks_by_column = sorted.iter().filter(|p| near(slot_of[p[0] as usize], slot_of[p[1] as usize])).count();
        let slots = if in_blocks_by_column > in_blocks_by_index + sorted.len() / 10 {
            sorted.iter_mut().for_each(|p| *p = [slot_of[p[0] as usize], slot_of[p[1] as usize]]);
            let by_key = key_order(&sorted, n);
            sorted = by_key.iter().map(|&k| sorted[k as usize]).collect();
            if carry {
                source = by_key.iter().map(|&k| source[k as usize]).collect();
            }
            slab = columns.iter().map(|&i| slab[i as usize]).collect();
            columns
        } else {
            Vec::new()
        };
        drop(slot_of);
        // The new list in groups (a counting sort, stable, so each group stays sorted).
        let slab_groups = blocks.group_count();
        let leftover = slab_groups + slabs.group_count();
        let group_of = |p: &[u32; 2]| {
            let (i, j) = (p[0] as usize, p[1] as usize);
            blocks
                .group_of((i / block_size) as u32, (j / block_size) as u32)
                .or_else(|| slabs.group_of(slab[i], slab[j]).map(|g| slab_groups + g))
                .unwrap_or(leftover)
        };
        let mut group_starts = vec![0u32; leftover + 2];
        for p in &sorted {
            group_starts[group_of(p) + 1] += 1;
        }
        for g in 0..=leftover {
            group_starts[g + 1] += group_starts[g];
        }
        let mut fill = group_starts.clone();
        let mut pairs = vec![[0u32; 2]; sorted.len()];
        let mut history = vec![0.0; sorted.len() * stride];
        for (m, p) in sorted.iter().enumerate() {
            let g = group_of(p);
            let at = fill[g] as usize;
            fill[g] += 1;
            pairs[at] = *p;
            if let Some(&k) = source.get(m).filter(|k| **k != u32::MAX) {
                let k = k as usize;
                history[at * stride..(at + 1) * stride].copy_from_slice(&old_history[k * stride..(k + 1) * stride]);
            }
        }
        let mut phase_starts: Vec<u32> = blocks.phase_starts().iter().map(|&g| g as u32).collect();
        phase_starts.extend(slabs.phase_starts().iter().map(|&g| (slab_groups + g) as u32));
        phase_starts.extend([leftover as u32, leftover as u32 + 1]);
        *self = PairList { pairs, stride, history, schedule: PairSchedule { group_starts, phase_starts }, slots, ..Default::default() };
        // Checked as a list read from a checkpoint is (a pass over the pairs, small beside the
        // search): several threads rely on it, and a schedule that failed would run in order.
        self.check_schedule(n);
    }

    /// A list of the given pairs of particles (the lower index first) and their history, with
    /// no schedule: it runs in order until it is rebuilt.
    pub(crate) fn unscheduled(pairs: Vec<[u32; 2]>, stride: usize, history: Vec<f64>) -> PairList {
        assert!(pairs.iter().all(|p| p[0] < p[1]) && history.len() == pairs.len() * stride);
        PairList { pairs, stride, history, ..Default::default() }
    }

    /// The list's stored parts: pairs, history stride, history, schedule and slots (for a
    /// layout of an older format to be read and written as it was).
    pub(crate) fn into_stored_parts(self) -> (Vec<[u32; 2]>, usize, Vec<f64>, PairSchedule, Vec<u32>) {
        (self.pairs, self.stride, self.history, self.schedule, self.slots)
    }

    /// A list from its stored parts ([`PairList::into_stored_parts`]), as one read from a
    /// stored state: its schedule is checked ([`PairList::check_schedule`]) when it becomes a
    /// simulation's.
    pub(crate) fn from_stored_parts(pairs: Vec<[u32; 2]>, stride: usize, history: Vec<f64>, schedule: PairSchedule, slots: Vec<u32>) -> PairList {
        PairList { pairs, stride, history, schedule, slots, ..Default::default() }
    }

    /// The listed pairs, in the order of [`PairList::schedule`], as slots of the pair loop
    /// ([`PairList::slots`]); [`PairList::particle_pairs`] gives the particles.
    pub fn pairs(&self) -> &[[u32; 2]] {
        &self.pairs
    }

    /// The particle in each slot of the pair loop, `None` where the slots are the particles'
    /// indices.
    pub fn slots(&self) -> Option<&[u32]> {
        (!self.slots.is_empty()).then_some(&self.slots[..])
    }

    /// The slot of each particle, `None` where the slots are the particles' indices.
    pub fn slot_of(&self) -> Option<&[u32]> {
        (!self.slot_of.is_empty()).then_some(&self.slot_of[..])
    }

    /// The particles of a listed pair (of slots), the lower index first.
    #[inline]
    pub fn particle_pair(&self, pair: &[u32; 2]) -> [usize; 2] {
        match self.slots() {
            Some(slots) => [slots[pair[0] as usize] as usize, slots[pair[1] as usize] as usize],
            None => [pair[0] as usize, pair[1] as usize],
        }
    }

    /// The particles of each listed pair, in list order.
    pub fn particle_pairs(&self) -> impl Iterator<Item = [usize; 2]> + '_ {
        self.pairs.iter().map(|p| self.particle_pair(p))
    }

    /// The order the pair loop may run the list in; `None` where the list has none that holds
    /// (then it is one group, run in order).
    pub fn schedule(&self) -> Option<&PairSchedule> {
        self.scheduled.then_some(&self.schedule)
    }

    /// Checks the schedule against the pairs of `n` particles (after each rebuild, and for a
    /// list read from a checkpoint): whether groups of one phase never share a particle. Returns
    /// whether it holds; where it does not, the list runs in order until the next rebuild.
    /// A list whose slots are not a permutation of the particles is dropped (rebuilt at the
    /// next step, without history).
    pub fn check_schedule(&mut self, n: usize) -> bool {
        if !self.slots.is_empty() && (self.slots.len() != n || !is_permutation(&self.slots)) {
            *self = PairList { stride: self.stride, ..Default::default() };
        }
        self.slot_of = if self.slots.is_empty() { Vec::new() } else { invert(&self.slots) };
        self.scheduled = self.schedule_holds(n);
        self.scheduled
    }

    /// Drops the schedule (read from a checkpoint format that had none): the list runs in order
    /// until it is rebuilt.
    pub(crate) fn forget_schedule(&mut self) {
        self.schedule = PairSchedule::default();
        self.scheduled = false;
    }

    /// Whether the schedule covers the list in groups whose phases touch disjoint particles.
    fn schedule_holds(&self, n: usize) -> bool {
        let s = &self.schedule;
        let groups = s.group_count();
        let starts_ok = s.group_starts.first() == Some(&0)
            && s.group_starts.last().map(|&e| e as usize) == Some(self.pairs.len())
            && s.group_starts.windows(2).all(|w| w[0] <= w[1]);
        let phases_ok = s.phase_starts.len() == PHASES + 1
            && s.phase_starts.first() == Some(&0)
            && s.phase_starts.last().map(|&e| e as usize) == Some(groups)
            && s.phase_starts.windows(2).all(|w| w[0] <= w[1]);
        if !starts_ok || !phases_ok || self.pairs.iter().any(|p| p[0].max(p[1]) as usize >= n) {
            return false;
        }
        // The last group that touched each particle in the phase being checked.
        let mut owner = vec![u32::MAX; n];
        for phase in s.phases() {
            owner.iter_mut().for_each(|o| *o = u32::MAX);
            for g in phase {
                for p in &self.pairs[s.group(g)] {
                    for &i in p {
                        let o = &mut owner[i as usize];
                        if *o != u32::MAX && *o != g as u32 {
                            return false;
                        }
                        *o = g as u32;
                    }
                }
            }
        }
        true
    }

    pub fn len(&self) -> usize {
        self.pairs.len()
    }
    pub fn is_empty(&self) -> bool {
        self.pairs.is_empty()
    }
    /// The history of the pair of particles `(i, j)`, if listed.
    pub fn history_of(&self, i: usize, j: usize) -> Option<&[f64]> {
        let key = pair_key(&match self.slot_of() {
            Some(slot_of) => [slot_of[i], slot_of[j]],
            None => [i as u32, j as u32],
        });
        let n = if self.schedule.group_count() > 0 {
            (0..self.schedule.group_count()).find_map(|g| {
                let range = self.schedule.group(g);
                self.pairs[range.clone()].binary_search_by_key(&key, pair_key).ok().map(|k| range.start + k)
            })
        } else {
            None
        }
        // Groups sorted otherwise (a checkpoint written before pairs were sorted by the larger
        // index, until the next rebuild), or no schedule.
        .or_else(|| self.pairs.iter().position(|p| pair_key(p) == key))?;
        Some(&self.history[n * self.stride..(n + 1) * self.stride])
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::particles::SphereSpec;
    use rand::{Rng, SeedableRng};

    /// Random spheres, in storage order along z where `ordered`.
    fn spheres(size: [f64; 3], n: usize, seed: u64, ordered: bool) -> Particles {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let mut specs: Vec<SphereSpec> = (0..n)
            .map(|_| {
                let position = Vec3::new(rng.gen::<f64>() * size[0], rng.gen::<f64>() * size[1], rng.gen::<f64>() * size[2]);
                let radius = 1e-3 * (0.8 + 0.4 * rng.gen::<f64>());
                SphereSpec { position, velocity: Vec3::zeros(), radius, material: 0, density: 1000.0, rotation_locked: false }
            })
            .collect();
        if ordered {
            specs.sort_by(|a, b| a.position.z.total_cmp(&b.position.z));
        }
        let mut particles = Particles::default();
        for s in specs {
            particles.push(s);
        }
        particles
    }

    const GAP: f64 = 1e-4;
    const SKIN: f64 = 4e-4;

    /// The list against all pairs by brute force, each group sorted, the schedule's phases
    /// checked, no pair left over; and how many pairs each phase holds.
    fn check(list: &mut PairList, domain: &Domain, particles: &Particles, block: usize) -> Vec<usize> {
        check_in(list, domain, particles, block, true)
    }

    /// [`check`], in the particles' own order unless `columns`.
    fn check_in(list: &mut PairList, domain: &Domain, particles: &Particles, block: usize, columns: bool) -> Vec<usize> {
        list.rebuild_with_blocks(domain, particles, GAP, SKIN, 3, Layout { block_particles: block, columns });
        let n = particles.len();
        let mut expected = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                let d = domain.minimum_image(particles.position[i] - particles.position[j]);
                if d.norm() < particles.radius[i] + particles.radius[j] + GAP + SKIN {
                    expected.push([i as u32, j as u32]);
                }
            }
        }
        let mut listed: Vec<[u32; 2]> = list.particle_pairs().map(|[i, j]| [i as u32, j as u32]).collect();
        assert!(listed.iter().all(|p| p[0] < p[1]), "each pair's lower index first");
        listed.sort_unstable();
        assert_eq!(listed, expected, "the listed pairs");
        assert!(list.schedule_holds(n), "a rebuilt list's schedule holds");
        let schedule = list.schedule().expect("a rebuilt list has a schedule");
        for g in 0..schedule.group_count() {
            assert!(list.pairs()[schedule.group(g)].windows(2).all(|w| pair_key(&w[0]) < pair_key(&w[1])), "group {g} sorted");
        }
        let per_phase: Vec<usize> = schedule.phases().map(|p| p.map(|g| schedule.group(g).len()).sum()).collect();
        assert_eq!(per_phase[PHASES - 1], 0, "no pair left over");
        per_phase
    }

    fn bed(n: usize, seed: u64, ordered: bool) -> (Domain, Particles) {
        let size = [0.02, 0.02, 0.01];
        (Domain::new(Vec3::zeros(), Vec3::new(size[0], size[1], size[2]), [true, true, false]), spheres(size, n, seed, ordered))
    }

    #[test]
    fn the_schedule_covers_every_pair_in_groups_of_disjoint_particles() {
        // Stored in no spatial order: index blocks of 100 take few pairs, the slabs (6 of
        // 3.3 mm along x, periodic) the rest.
        let (domain, particles) = bed(1500, 1, false);
        let mut list = PairList::default();
        let phases = check_in(&mut list, &domain, &particles, 100, false);
        let total: usize = phases.iter().sum();
        assert!(phases[..3].iter().sum::<usize>() < total / 5 && phases[3..6].iter().all(|&p| p > 0), "{phases:?}");
        assert_eq!(list.schedule.group_count(), (15 + 14) + (6 + 6) + 1, "15 blocks, 6 slabs, their boundaries and the group left over");
        // Stored along z: the blocks take nearly all.
        let (domain, particles) = bed(1500, 2, true);
        let phases = check(&mut list, &domain, &particles, 300);
        assert!(phases[..3].iter().sum::<usize>() > 9 * phases.iter().sum::<usize>() / 10 && phases[1] > 0 && phases[2] > 0, "{phases:?}");
        // A tall column (slabs along z, not periodic), and a box too small for two slabs.
        let domain = Domain::new(Vec3::zeros(), Vec3::new(0.008, 0.008, 0.05), [false; 3]);
        let phases = check(&mut list, &domain, &spheres([0.008, 0.008, 0.05], 1200, 3, false), 50);
        assert!(phases[3..6].iter().all(|&p| p > 0), "{phases:?}");
        let domain = Domain::new(Vec3::zeros(), Vec3::new(0.004, 0.004, 0.004), [true; 3]);
        check(&mut list, &domain, &spheres([0.004; 3], 20, 4, false), 5);
    }

    /// For each particle, the groups that add to its sum, in the order they run.
    fn groups_seen(list: &PairList, n: usize, order: impl IntoIterator<Item = usize>) -> Vec<Vec<usize>> {
        let schedule = list.schedule().unwrap();
        let mut seen = vec![Vec::new(); n];
        for g in order {
            for p in &list.pairs()[schedule.group(g)] {
                for &i in p {
                    if seen[i as usize].last() != Some(&g) {
                        seen[i as usize].push(g);
                    }
                }
            }
        }
        seen
    }

    #[test]
    fn a_block_sweep_and_the_block_pair_tasks_give_every_particle_its_groups_in_the_order_of_the_phases() {
        let (domain, particles) = bed(3000, 6, true);
        let mut list = PairList::default();
        // Blocks of 150 and 231 spheres: 20 and 13 blocks (the last without a partner), with
        // pairs across every boundary.
        for block in [150, 231] {
            let phases = check(&mut list, &domain, &particles, block);
            assert!(phases[1] > 0 && phases[2] > 0, "{phases:?}");
            let schedule = list.schedule().unwrap().clone();
            let by_phase = groups_seen(&list, 3000, 0..schedule.group_count());
            let blocks = 3000usize.div_ceil(block);
            let sweep = schedule.block_sweep().expect("a rebuilt list's phases");
            // Every group of the block phases once, and the rest in phase order.
            let mut sorted = sweep.clone();
            sorted.sort_unstable();
            assert_eq!(sorted, (0..blocks + blocks - 1).collect::<Vec<_>>(), "blocks of {block}");
            let rest = schedule.phases().skip(BLOCK_PHASES).flatten();
            let by_sweep = groups_seen(&list, 3000, sweep.into_iter().chain(rest));
            assert_eq!(by_sweep, by_phase, "blocks of {block}");
            // The tasks for several threads: the groups of the first two phases, each once,
            // tasks touching disjoint particles, and in any order of the tasks each particle
            // meets its groups as phase by phase.
            let tasks = schedule.block_pair_tasks().expect("a rebuilt list's phases");
            assert_eq!(tasks.len(), blocks.div_ceil(2), "blocks of {block}");
            let mut sorted: Vec<usize> = tasks.iter().flatten().copied().collect();
            sorted.sort_unstable();
            let first_two = schedule.phases().take(2).flatten().collect::<Vec<_>>();
            assert_eq!(sorted, first_two, "blocks of {block}");
            let mut owner = vec![usize::MAX; 3000];
            for (t, task) in tasks.iter().enumerate() {
                for &g in task {
                    for &i in list.pairs()[schedule.group(g)].iter().flatten() {
                        assert!(owner[i as usize] == usize::MAX || owner[i as usize] == t, "particle {i} in two tasks");
                        owner[i as usize] = t;
                    }
                }
            }
            let odd_phase = schedule.phases().nth(2).unwrap();
            let later = odd_phase.chain(schedule.phases().skip(BLOCK_PHASES).flatten());
            let by_tasks = groups_seen(&list, 3000, tasks.into_iter().rev().flatten().chain(later));
            assert_eq!(by_tasks, by_phase, "blocks of {block}");
        }
        // A schedule laid out otherwise has neither.
        let mut odd = list.schedule().unwrap().clone();
        odd.phase_starts[2] += 1;
        assert!(odd.block_sweep().is_none() && odd.block_pair_tasks().is_none());
    }

    #[test]
    fn history_is_carried_over_a_rebuild_and_a_broken_schedule_is_refused() {
        let (domain, mut particles) = bed(800, 5, false);
        let mut list = PairList::default();
        check_in(&mut list, &domain, &particles, 100, false);
        for (k, h) in list.history.chunks_mut(3).enumerate() {
            h[0] = k as f64 + 0.5;
        }
        let before: Vec<([usize; 2], f64)> = list.particle_pairs().zip(list.history.chunks(3)).map(|(p, h)| (p, h[0])).collect();
        // A seventh of the spheres moved by a quarter slab (across slab boundaries), then a rebuild.
        for i in (0..800).step_by(7) {
            particles.position[i].x = (particles.position[i].x + 8e-4) % 0.02;
        }
        check_in(&mut list, &domain, &particles, 100, false);
        let mut carried = 0;
        for (p, h) in before {
            if let Some(now) = list.history_of(p[0], p[1]) {
                assert_eq!(now[0], h, "history of {p:?}");
                carried += 1;
            }
        }
        assert!(carried > 500, "{carried} pairs carried over");
        assert!(list.history.chunks(3).any(|h| h[0] == 0.0), "pairs new since the move have no history");
        assert!(list.check_schedule(800) && list.schedule().is_some());
        assert!(!list.check_schedule(10) && list.schedule().is_none(), "indices beyond the particles");
        // Two groups of one phase (slabs 0 and 1) sharing a particle: refused.
        let first_slab = list.schedule.phase_starts[3] as usize;
        let (g0, g1) = (list.schedule.group(first_slab), list.schedule.group(first_slab + 1));
        assert!(!g0.is_empty() && !g1.is_empty());
        let shared = list.pairs[g0.start][0];
        list.pairs[g1.start][0] = shared;
        assert!(!list.check_schedule(800) && list.schedule().is_none(), "a particle shared within a phase");
    }

    /// A lattice `nx` x `nx` x `layers` of spheres 2.1 mm apart, stored layer by layer.
    fn layered_lattice(nx: usize, layers: usize) -> (Domain, Particles) {
        let spacing = 2.1e-3;
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let mut particles = Particles::default();
        for k in 0..layers {
            for j in 0..nx {
                for i in 0..nx {
                    let position = Vec3::new((i as f64 + 0.5) * spacing, (j as f64 + 0.5) * spacing, (k as f64 + 0.5) * spacing);
                    let radius = 1e-3 * rng.gen_range(0.95..1.05);
                    particles.push(SphereSpec { position, velocity: Vec3::zeros(), radius, material: 0, density: 1000.0, rotation_locked: false });
                }
            }
        }
        let l = nx as f64 * spacing;
        (Domain::new(Vec3::zeros(), Vec3::new(l, l, 0.05), [true, true, false]), particles)
    }

    /// A lattice wider than an index block, stored layer by layer: its neighbours a layer apart
    /// are 6,400 indices apart, beyond the blocks, so the list runs in column slots and the
    /// blocks' phases take nine pairs in ten or more; every pair is listed once, its lower index
    /// first, and the history follows the particles over a rebuild that moves the slots. A
    /// narrow one stays in its own order.
    #[test]
    fn a_wide_bed_stored_layer_by_layer_runs_in_column_slots() {
        let (domain, mut particles) = layered_lattice(80, 3);
        let mut list = PairList::default();
        let phases = check(&mut list, &domain, &particles, BLOCK_PARTICLES);
        let slots = list.slots().expect("column slots for a wide layered bed").to_vec();
        assert!(is_permutation(&slots) && slots.len() == particles.len());
        let total: usize = phases.iter().sum();
        assert!(phases[..BLOCK_PHASES].iter().sum::<usize>() >= 9 * total / 10, "{phases:?}");
        // In the particles' own order the layers' pairs fall outside the blocks.
        let own: usize = list.particle_pairs().filter(|p| (p[0] / BLOCK_PARTICLES).abs_diff(p[1] / BLOCK_PARTICLES) <= 1).count();
        assert!(own < 8 * total / 10, "{own} of {total} near in index");
        for (k, h) in list.history.chunks_mut(3).enumerate() {
            h[0] = k as f64 + 0.5;
        }
        let before: Vec<([usize; 2], f64)> = list.particle_pairs().zip(list.history.chunks(3)).map(|(p, h)| (p, h[0])).collect();
        // Every fifth sphere moved by half a diameter along y: the cells, so the slots, change.
        for i in (0..particles.len()).step_by(5) {
            particles.position[i] = domain.wrap(particles.position[i] + Vec3::new(0.0, 1e-3, 0.0));
        }
        check(&mut list, &domain, &particles, BLOCK_PARTICLES);
        assert_ne!(list.slots().expect("still in column slots"), &slots[..], "the move changes the slots");
        let carried = before.iter().filter(|(p, h)| list.history_of(p[0], p[1]).map(|now| assert_eq!(now[0], *h, "history of {p:?}")).is_some()).count();
        assert!(carried > before.len() / 2, "{carried} of {} pairs carried over", before.len());
        let (domain, particles) = layered_lattice(20, 3);
        check(&mut list, &domain, &particles, BLOCK_PARTICLES);
        assert!(list.slots().is_none(), "a bed narrower than a block keeps its order");
    }
}
