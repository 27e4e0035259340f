//! A certified lower bound on the minimum peak back-EMF (29)-(36) for any model, tight on flux maps.
//!
//! The figure bounded is the contract's peak voltage per unit speed, the largest central difference
//! `c = max_k |Phi(k+1) - Phi(k-1)|` over the periodic grid (`ProfileMetrics::peak_voltage_v` is
//! `w c / (2 period / N)`). Every profile a design returns is a ripple-free profile, so its reported
//! peak is at least the global minimum of `c` over all ripple-free profiles, which this bounds from
//! below. (Min-voltage bounds `max(c, 2 |Phi(k+1) - Phi(k)|)`, at least `c`; a bound on that step
//! measure would not bound the reported figure, whose minimum may be lower.)
//!
//! **The problem.** Is there a profile with `max_k |Phi(k+1) - Phi(k-1)| <= c`, `0 <= Phi_k <= cap_k`
//! (34a) and every group's torque `Σ_i T_i(Phi_i) = T~` (34b)? The slope rows link the samples two
//! apart, `(k, k+2 mod N)`, the wrap included (one phase's profile over a tooth period, periodic).
//! The torque rows are not convex in the fluxes, nor in `Phi²` on a saturated map.
//!
//! **The relaxation.** Two variables per sample: a coordinate `z_k = G_k(Phi_k)` and the phase
//! torque `τ_k` (per design torque), with the group rows `Σ_i τ_i = 1` linear and exact.
//! - `G_k` is piecewise linear over `NODES + 1` equally spaced fluxes in `[0, cap_k]`, increasing,
//!   `G_k(cap_k) = 1`, shaped from the phase's own torque ([`growth`]): as close as it can be to
//!   making the torque concave in `G_k` where it rises and convex where it falls, while the cell
//!   slopes of `G_k` stay log-concave; `(Phi / cap)²` where the torque is insignificant.
//! - `(z_k, τ_k)` lies in the convex hull of the curve `{(G_k(phi), T_k(phi) / T~)}`, from its
//!   values at the nodes, each widened upwards and downwards by the larger second difference of
//!   the torque at the ends of its two cells: on a cell that is twice what a kink inside it can put
//!   between the torque and its chord, eight times what a smooth curve can (the tables'
//!   interpolation patches are far wider than a cell), and `G_k` is linear on each cell, so the
//!   curve over the cell lies in the hull of its ends' widened points.
//! - Each link, `A_k(c) = {(G_k(phi), G_{k+2}(phi')) : |phi - phi'| <= c, 0 <= phi <= cap_k,
//!   0 <= phi' <= cap_{k+2}}`, is replaced by its convex hull, exactly: the map
//!   `(phi, phi') -> (G_k(phi), G_{k+2}(phi'))` is affine on each product of cells, so the image of
//!   the band is the union of the images of the polygons `cell × cell ∩ band`, each the hull of its
//!   vertices' images; those vertices are node pairs in the band and the band's edges
//!   `phi' = phi ± c` met with node lines. So the hull is that of, for every node `phi_i` of one
//!   sample, the least and largest `G` of the other over `[phi_i - c, phi_i + c]` (at its nodes in
//!   there and at both ends), paired with `G(phi_i)`; and the same with the roles swapped.
//! - Facets of each hull are then dropped where the polygon they leave is at most
//!   `FACET_TOLERANCE` outside it (a subset of a convex polygon's facets bounds a larger set, so
//!   this keeps the relaxation valid); each coordinate also keeps its range.
//!
//! **Flux boxes.** Before the LP at `c`, each sample's flux range is cut to a box that every
//! profile with slopes within `c` must lie in ([`Relaxation::boxes`], feasibility-based bound
//! tightening to a fixpoint): a link keeps each box within `c` of the other's, and in a group a
//! phase keeps only the fluxes whose torque range (a fine table of its torque, each cell widened by
//! its margin as above) meets what the design torque less the others' largest and least torques
//! within their boxes leaves it. An empty box proves at once that no profile has a peak `c`;
//! otherwise the coordinates and the hulls are rebuilt over the boxes. A box a fraction of
//! `[0, cap]` wide makes both the link hulls' lens and the torque hulls' chords that much smaller:
//! on the 8/6 at 10 % of its largest ripple-free torque (360 samples) the gap fell from 17 % to
//! 3 %, on the noisy-current table from 92 % to 21 %.
//!
//! Every ripple-free profile with slopes within `c` maps into every link's hull and every sample's
//! torque hull and meets the group rows, so an infeasible LP at `c` proves that no profile has a
//! peak of `c` or below (the true sets only shrink as `c` falls). The LP minimizes the largest
//! group-torque mismatch `s`; `s > SHORTFALL` (a thousand times the solver's tolerance) is the
//! proof. A bisection on `c` then gives the largest `c` so proved. The choice of `G` only decides
//! how tight the bound is, never whether it holds: two smoothings of the shaping are tried
//! ([`SMOOTHINGS`]) and the larger bound is kept.
//!
//! **How tight, and what is left.** A link's set is a thin band (width `c`) along the curve
//! `(G_k(phi), G_{k+2}(phi))`: its hull is the band itself only where that curve is straight,
//! that is where the two coordinates have the same shape (for `Phi²` on both, whatever the caps).
//! Where neighbouring coordinates differ in shape, the hull is the lens between the curve and its
//! chord, which is far wider than the band on a fine grid; and where a coordinate is less convex
//! than the torque needs, the torque's hull is a chord above the curve. The two pull opposite
//! ways (one coordinate for every sample makes the links exact but the torque hull loose in the
//! saturated part, one shaped per sample the reverse), which is what is left of the gap on a
//! noisy table, whose torque slopes change from sample to sample. On tiny grids (two samples a
//! phase, `c` comparable with the flux range) the bound is within 0.6 % of a brute-force global
//! minimum.
//!
//! For the separable model the sets are convex with `G = (Phi / cap)²` (`z' <= (sqrt(z) + c')²`
//! is concave in `z`, `(sqrt(z) - c')_+²` convex) and the torque is linear in it; the smoothed
//! shaping stays within 1.1 % of the minimum (the tests).

use super::lp::Problem;
use super::Grid;

/// Cells of each sample's flux range.
const NODES: usize = 128;
/// A facet is dropped when the polygon left is at most this outside the hull (normalized units:
/// torque per design torque, `Phi²` per `cap²`).
const FACET_TOLERANCE: f64 = 1e-5;
/// The group-torque mismatch (per design torque) that proves an LP infeasible.
const SHORTFALL: f64 = 1e-6;
/// Relative width of the bracket at which the bisection stops.
const BISECTION_TOLERANCE: f64 = 1e-4;
/// A phase whose torque at the cap is below this (per design torque) in magnitude takes
/// `(Phi / cap)²` as its coordinate.
const SIGNIFICANT: f64 = 1e-2;
/// The coordinate grows at most as `Phi^(1 + RHO)` does.
const RHO: f64 = 2.5;
/// The smoothings of the torque's slopes tried (cells either side): each gives a valid bound, the
/// largest is kept.
pub(crate) const SMOOTHINGS: [usize; 2] = [2, 8];

/// One sample's coordinate `g(phi)` at the nodes `phi_m = lo + m (hi - lo) / (len - 1)` of its flux
/// box `[lo, hi]`, with range tables.
struct Coordinate {
    lo: f64,
    hi: f64,
    g: Vec<f64>,
    /// `min[l][m]`, `max[l][m]`: least and largest of `g[m..m + 2^l]`.
    min: Vec<Vec<f64>>,
    max: Vec<Vec<f64>>,
}

impl Coordinate {
    fn new(lo: f64, hi: f64, g: Vec<f64>) -> Self {
        let mut min = vec![g.clone()];
        let mut max = vec![g.clone()];
        let mut width = 1;
        while 2 * width <= g.len() {
            let (lo, hi) = (&min[min.len() - 1], &max[max.len() - 1]);
            let next_lo = (0..=g.len() - 2 * width).map(|m| lo[m].min(lo[m + width])).collect();
            let next_hi = (0..=g.len() - 2 * width).map(|m| hi[m].max(hi[m + width])).collect();
            min.push(next_lo);
            max.push(next_hi);
            width *= 2;
        }
        Coordinate { lo, hi, g, min, max }
    }
    fn cells(&self) -> usize {
        self.g.len() - 1
    }
    fn step(&self) -> f64 {
        (self.hi - self.lo) / self.cells() as f64
    }
    fn node(&self, m: usize) -> f64 {
        self.lo + self.step() * m as f64
    }
    /// The interpolated coordinate at `phi` in `[lo, hi]`.
    fn at(&self, phi: f64) -> f64 {
        if !(self.hi > self.lo) {
            return self.g[0];
        }
        let cells = self.cells();
        let u = ((phi - self.lo) / self.step()).clamp(0.0, cells as f64);
        let m = (u.floor() as usize).min(cells - 1);
        let t = u - m as f64;
        self.g[m] + t * (self.g[m + 1] - self.g[m])
    }
    /// Least and largest of `g` at the nodes `first..=last`.
    fn nodes_range(&self, first: usize, last: usize) -> (f64, f64) {
        let len = last - first + 1;
        let l = usize::BITS as usize - 1 - len.leading_zeros() as usize;
        let w = 1 << l;
        (self.min[l][first].min(self.min[l][last + 1 - w]), self.max[l][first].max(self.max[l][last + 1 - w]))
    }
    /// Least and largest of the interpolated coordinate over `[lo, hi] ∩ [self.lo, self.hi]`,
    /// `None` if empty.
    fn range(&self, lo: f64, hi: f64) -> Option<(f64, f64)> {
        let (lo, hi) = (lo.max(self.lo), hi.min(self.hi));
        if lo > hi {
            return None;
        }
        let (a, b) = (self.at(lo), self.at(hi));
        let (mut least, mut most) = (a.min(b), a.max(b));
        if self.hi > self.lo {
            // Nodes inside, leaning outwards at rounding level (an extra node only widens the hull).
            let cells = self.cells();
            let first = (((lo - self.lo) / self.step() - 1e-9).ceil().max(0.0) as usize).min(cells);
            let last = (((hi - self.lo) / self.step() + 1e-9).floor().max(0.0) as usize).min(cells);
            if first <= last {
                let (l, h) = self.nodes_range(first, last);
                least = least.min(l);
                most = most.max(h);
            }
        }
        Some((least, most))
    }
    fn bounds(&self) -> (f64, f64) {
        let lo = self.g.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = self.g.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        (lo, hi)
    }
}

/// The halfplanes `n_1 x + n_2 y <= h` of a convex polygon containing `points` widened by the box
/// `[-eps_x, eps_x] × [-eps_y, eps_y]`: the convex hull's edges, moved out by the box's support, after
/// dropping those whose removal leaves a polygon at most `FACET_TOLERANCE` outside the hull. Empty
/// for fewer than two distinct points (the coordinates' ranges then bound the set).
fn facets(points: &mut [(f64, f64)], eps_x: f64, eps_y: f64) -> Vec<(f64, f64, f64)> {
    points.sort_unstable_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0);
    // Andrew's monotone chain, counter-clockwise.
    let mut hull: Vec<(f64, f64)> = Vec::with_capacity(points.len() + 1);
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &(f64, f64)>> =
            if pass == 0 { Box::new(points.iter()) } else { Box::new(points.iter().rev()) };
        for &p in iter {
            while hull.len() >= start + 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    if hull.len() < 2 {
        return Vec::new();
    }
    // Edge `i` from vertex `i` to `i + 1`: outward normal `(dy, -dx)`, scaled to unit length.
    let m = hull.len();
    let lines: Vec<(f64, f64, f64)> = (0..m)
        .map(|i| {
            let (p, q) = (hull[i], hull[(i + 1) % m]);
            let (nx, ny) = (q.1 - p.1, p.0 - q.0);
            let norm = nx.hypot(ny);
            let (nx, ny) = (nx / norm, ny / norm);
            (nx, ny, nx * p.0 + ny * p.1)
        })
        .collect();
    let mut kept: Vec<usize> = (0..m).collect();
    if m >= 4 {
        loop {
            let mut removed = false;
            let mut j = 0;
            while j < kept.len() && kept.len() > 3 {
                let len = kept.len();
                let (prev, this, next) = (kept[(j + len - 1) % len], kept[j], kept[(j + 1) % len]);
                let (a, b) = (lines[prev], lines[next]);
                let det = a.0 * b.1 - a.1 * b.0;
                // Only when the neighbours turn by less than half a turn do they meet outside.
                if det > 1e-12 {
                    let x = (a.2 * b.1 - a.1 * b.2) / det;
                    let y = (a.0 * b.2 - a.2 * b.0) / det;
                    // The new corner's height over every original edge it passes (this one and
                    // those dropped next to it).
                    let mut excess = 0.0f64;
                    let mut e = (prev + 1) % m;
                    while e != next {
                        let l = lines[e];
                        excess = excess.max(l.0 * x + l.1 * y - l.2);
                        e = (e + 1) % m;
                    }
                    let _ = this;
                    if excess <= FACET_TOLERANCE {
                        kept.remove(j);
                        removed = true;
                        continue;
                    }
                }
                j += 1;
            }
            if !removed {
                break;
            }
        }
    }
    kept.iter()
        .map(|&i| {
            let (nx, ny, h) = lines[i];
            (nx, ny, h + nx.abs() * eps_x + ny.abs() * eps_y + 1e-12)
        })
        .collect()
}

/// The cell-to-cell growth `r` of a phase's coordinate, from its torque `t` at the nodes (per
/// design torque), or `None` where the torque at the cap is below `significant` in magnitude (the
/// coordinate is then `(Phi / cap)²`).
///
/// The coordinate `G` is piecewise linear over the nodes, its cell slopes growing by `exp(r_i)`
/// from cell `i` to `i + 1`. With `r` non-increasing the link sets of two samples with the same `G`
/// are convex (`G'` log-concave: the band's edge `G(G^{-1}(z) + c)` is concave in `z`). With `r_i`
/// at least the growth `ℓ_i` of the torque's own cell slopes where the torque rises (at most where
/// it falls), the torque is concave in `G` (convex where it falls), so the hull of the curve
/// `(G, T)` is the torque itself on the side that bounds what a phase can give. `ℓ` is taken from
/// the cell slopes averaged over `smoothing` cells either side (a noisy table's slopes would
/// otherwise make `G` needlessly steep) and held within `±RHO / (i + 1)` (at most the growth of
/// `Phi^(1 + RHO)`); `r` is its running maximum from the top (rising torque) or minimum from zero
/// (falling). None of this is needed for the bound to hold, only for it to be tight: any
/// coordinate gives a relaxation.
fn growth(t: &[f64], significant: f64, smoothing: usize) -> Option<Vec<f64>> {
    let top = t[t.len() - 1];
    if !(top.abs() >= significant) {
        return None;
    }
    let sign = top.signum();
    let d: Vec<f64> = t.windows(2).map(|w| sign * (w[1] - w[0])).collect();
    let cells = d.len();
    let d: Vec<f64> = (0..cells)
        .map(|i| {
            let (a, b) = (i.saturating_sub(smoothing), (i + smoothing).min(cells - 1));
            d[a..=b].iter().sum::<f64>() / (b - a + 1) as f64
        })
        .collect();
    let largest = d.iter().copied().fold(0.0, f64::max);
    let d: Vec<f64> = d.iter().map(|v| v.max(1e-6 * largest)).collect();
    let mut r: Vec<f64> = d
        .windows(2)
        .enumerate()
        .map(|(i, w)| {
            let most = RHO / (i as f64 + 1.0);
            (w[1] / w[0]).ln().clamp(-most, most)
        })
        .collect();
    if sign > 0.0 {
        for i in (0..r.len().saturating_sub(1)).rev() {
            r[i] = r[i].max(r[i + 1]);
        }
    } else {
        for i in 1..r.len() {
            r[i] = r[i].min(r[i - 1]);
        }
    }
    Some(r)
}

/// The coordinate's node values from its growth `r` ([`growth`]): `G(0) = 0`, `G(cap) = 1`.
fn from_growth(r: &[f64]) -> Vec<f64> {
    let mut g = Vec::with_capacity(r.len() + 3);
    g.push(0.0);
    g.push(1.0);
    let (mut log, mut total) = (0.0f64, 1.0);
    for ri in r {
        log += ri;
        total += log.exp();
        g.push(total);
    }
    g.iter().map(|v| v / total).collect()
}

/// Cells of each sample's flux range in the tables the box tightening reads ([`Relaxation::boxes`]).
const BOX_NODES: usize = 4 * NODES;
/// Most sweeps of the box tightening.
const BOX_SWEEPS: usize = 200;

/// One sample's relaxation over its flux box: the coordinate and its torque hull's facets.
struct Part {
    coord: Coordinate,
    /// The facets of the sample's (coordinate, torque per design torque) hull.
    torque_facets: Vec<(f64, f64, f64)>,
}

impl Part {
    /// The coordinate over `[lo, hi]` (within `[0, cap]`) shaped by [`growth`] with `smoothing`, and
    /// the hull of its torque.
    fn new(grid: &Grid, k: usize, torque: f64, smoothing: usize, lo: f64, hi: f64) -> Self {
        let width = (hi - lo).max(0.0);
        let flux = |m: usize| lo + width * m as f64 / NODES as f64;
        let t: Vec<f64> = (0..=NODES).map(|m| grid.torque(k, flux(m)) / torque).collect();
        // What the torque can do inside a cell beyond its chord: the second differences at
        // the cell's two ends (none at the range's ends, where one neighbour is taken).
        let second: Vec<f64> = t.windows(3).map(|w| (w[2] - 2.0 * w[1] + w[0]).abs()).collect();
        let at = |m: usize| second[m.clamp(1, NODES - 1) - 1];
        let cell: Vec<f64> = (0..NODES).map(|i| at(i).max(at(i + 1))).collect();
        let g = if !(width > 0.0) {
            vec![0.0; NODES + 1]
        } else if let Some(r) = growth(&t, SIGNIFICANT, smoothing) {
            from_growth(&r)
        } else {
            (0..=NODES).map(|i| (i as f64 / NODES as f64).powi(2)).collect()
        };
        // Each node's torque widened by the larger margin of its two cells: on a cell, where
        // `G` is linear, the curve then lies in the hull of its ends' widened points.
        let mut pts: Vec<(f64, f64)> = (0..=NODES)
            .flat_map(|m| {
                let e = cell[m.min(NODES - 1)].max(cell[m.saturating_sub(1)]);
                [(g[m], t[m] - e), (g[m], t[m] + e)]
            })
            .collect();
        Part { torque_facets: facets(&mut pts, 0.0, 0.0), coord: Coordinate::new(lo, lo + width, g) }
    }
}

/// One sample's torque per design torque over `[0, cap]` at [`BOX_NODES`] cells, and each cell's
/// margin (what the torque can do inside it beyond its chord, as in [`Part::new`]).
struct TorqueTable {
    t: Coordinate,
    margin: Vec<f64>,
}

impl TorqueTable {
    fn new(grid: &Grid, k: usize, torque: f64) -> Self {
        let cap = grid.cap[k].max(0.0);
        let t: Vec<f64> = (0..=BOX_NODES).map(|m| grid.torque(k, cap * m as f64 / BOX_NODES as f64) / torque).collect();
        let second: Vec<f64> = t.windows(3).map(|w| (w[2] - 2.0 * w[1] + w[0]).abs()).collect();
        let at = |m: usize| second[m.clamp(1, BOX_NODES - 1) - 1];
        let margin = (0..BOX_NODES).map(|i| at(i).max(at(i + 1))).collect();
        TorqueTable { t: Coordinate::new(0.0, cap, t), margin }
    }
    /// The cells `first..=last` that `[lo, hi]` touches.
    fn cells(&self, lo: f64, hi: f64) -> (usize, usize) {
        if !(self.t.hi > 0.0) {
            return (0, 0);
        }
        let step = self.t.step();
        let first = ((lo / step).floor().max(0.0) as usize).min(BOX_NODES - 1);
        let last = ((hi / step).ceil().max(1.0) as usize - 1).clamp(first, BOX_NODES - 1);
        (first, last)
    }
    /// The torque's range over the cell `m`, widened by its margin.
    fn cell(&self, m: usize) -> (f64, f64) {
        let (a, b) = (self.t.g[m], self.t.g[m + 1]);
        let e = self.margin[m];
        (a.min(b) - e, a.max(b) + e)
    }
    /// A range that holds the torque at every flux in `[lo, hi]`: the cells' it touches.
    fn range(&self, lo: f64, hi: f64) -> (f64, f64) {
        let (first, last) = self.cells(lo, hi);
        let (least, most) = self.t.nodes_range(first, last + 1);
        let e = self.margin[first..=last].iter().copied().fold(0.0, f64::max);
        (least - e, most + e)
    }
}

/// The relaxation of a grid at a design torque: per sample the coordinate and the torque hull over
/// the flux box the tightening leaves at each slope bound (or over `[0, cap]`).
pub(crate) struct Relaxation<'g, 'a> {
    grid: &'g Grid<'a>,
    torque: f64,
    smoothing: usize,
    tables: Vec<TorqueTable>,
    /// Over `[0, cap]`: the relaxation where the tightening leaves the boxes whole.
    whole: Vec<Part>,
}

impl<'g, 'a> Relaxation<'g, 'a> {
    /// The relaxation at `torque` with the coordinates [`growth`] shapes with `smoothing`.
    pub fn new(grid: &'g Grid<'a>, torque: f64, smoothing: usize) -> Self {
        let tables = (0..grid.n).map(|k| TorqueTable::new(grid, k, torque)).collect();
        let whole = (0..grid.n).map(|k| Part::new(grid, k, torque, smoothing, 0.0, grid.cap[k].max(0.0))).collect();
        Relaxation { grid, torque, smoothing, tables, whole }
    }

    /// Flux boxes `[lo_k, hi_k]` that hold every ripple-free profile whose central differences are
    /// at most `c`, or `None` when they prove that there is none (an empty box). From `[0, cap]`,
    /// two rules are applied in turn until nothing moves (feasibility-based bound tightening):
    /// - a link `|Phi_a - Phi_b| <= c` (samples two apart, the wrap included) keeps each box within
    ///   `c` of the other's (forward and backward sweeps round the period);
    /// - in a group, a phase must give the design torque less what the others can give within
    ///   their boxes (their torque ranges from [`TorqueTable::range`]), so its box loses the cells
    ///   at either end whose own torque range (the table's two nodes widened by the cell's margin)
    ///   misses that.
    ///
    /// Both rules only remove fluxes no such profile has, so the boxes hold every one of them.
    fn boxes(&self, c: f64) -> Option<Vec<(f64, f64)>> {
        let grid = self.grid;
        let n = grid.n;
        let mut lo = vec![0.0f64; n];
        let mut hi: Vec<f64> = grid.cap.iter().map(|c| c.max(0.0)).collect();
        let moved = |a: f64, b: f64, cap: f64| (a - b).abs() > 1e-9 * cap.max(1e-300);
        let mut ranges = Vec::with_capacity(grid.p);
        for _ in 0..BOX_SWEEPS {
            let mut changed = false;
            if n > 2 {
                for pass in 0..2 {
                    for step in 0..n {
                        let a = if pass == 0 { step } else { n - 1 - step };
                        let b = if pass == 0 { (a + 2) % n } else { (a + n - 2) % n };
                        let (l, h) = (lo[a] - c, hi[a] + c);
                        if l > lo[b] {
                            changed |= moved(l, lo[b], hi[b]);
                            lo[b] = l;
                        }
                        if h < hi[b] {
                            changed |= moved(h, hi[b], hi[b]);
                            hi[b] = h;
                        }
                        if lo[b] > hi[b] {
                            return None;
                        }
                    }
                }
            }
            for g in 0..grid.k {
                ranges.clear();
                ranges.extend(grid.group(g).map(|i| (i, self.tables[i].range(lo[i], hi[i]))));
                let least: f64 = ranges.iter().map(|r| r.1 .0).sum();
                let most: f64 = ranges.iter().map(|r| r.1 .1).sum();
                for &(i, (l, h)) in &ranges {
                    // What phase `i` must give (per design torque), the others within their boxes.
                    let (need_lo, need_hi) = (1.0 - (most - h), 1.0 - (least - l));
                    let table = &self.tables[i];
                    let fits = |m: usize| {
                        let (a, b) = table.cell(m);
                        b >= need_lo && a <= need_hi
                    };
                    let (first, last) = table.cells(lo[i], hi[i]);
                    let up = (first..=last).find(|m| fits(*m))?;
                    let down = (first..=last).rev().find(|m| fits(*m))?;
                    let step = table.t.step();
                    let (l2, h2) = (lo[i].max(up as f64 * step), hi[i].min((down + 1) as f64 * step));
                    if moved(l2, lo[i], hi[i]) || moved(h2, hi[i], hi[i]) {
                        changed = true;
                    }
                    lo[i] = l2;
                    hi[i] = h2;
                    if lo[i] > hi[i] {
                        return None;
                    }
                }
            }
            if !changed {
                break;
            }
        }
        Some(lo.into_iter().zip(hi).collect())
    }

    /// The LP at the slope bound `c` (Wb, the central difference) over the samples' `parts`:
    /// variables `z` (one a sample), `τ` (one a sample), `s`; minimize the largest group mismatch `s`.
    fn problem(&self, c: f64, parts: &[Part]) -> Problem {
        let n = self.grid.n;
        let s = 2 * n;
        let mut lp = Problem::new(s + 1);
        let mut pts = Vec::with_capacity(4 * (NODES + 1));
        for a in 0..n {
            let b = (a + 2) % n;
            if a == b {
                continue;
            }
            let (ca, cb) = (&parts[a].coord, &parts[b].coord);
            pts.clear();
            for i in 0..=NODES {
                let phi = ca.node(i);
                if let Some((lo, hi)) = cb.range(phi - c, phi + c) {
                    pts.push((ca.g[i], lo));
                    pts.push((ca.g[i], hi));
                }
                let phi = cb.node(i);
                if let Some((lo, hi)) = ca.range(phi - c, phi + c) {
                    pts.push((lo, cb.g[i]));
                    pts.push((hi, cb.g[i]));
                }
            }
            for (nx, ny, h) in facets(&mut pts, 0.0, 0.0) {
                lp.le(vec![(a, nx), (b, ny)], h);
            }
        }
        for (k, part) in parts.iter().enumerate() {
            let (lo, hi) = part.coord.bounds();
            lp.le(vec![(k, 1.0)], hi);
            lp.le(vec![(k, -1.0)], -lo);
            for &(nx, ny, h) in &part.torque_facets {
                lp.le(vec![(k, nx), (n + k, ny)], h);
            }
        }
        for g in 0..self.grid.k {
            let row: Vec<(usize, f64)> = self.grid.group(g).map(|i| (n + i, 1.0)).collect();
            let mut up = row.clone();
            up.push((s, -1.0));
            lp.le(up, 1.0);
            let mut down: Vec<(usize, f64)> = row.iter().map(|(i, v)| (*i, -v)).collect();
            down.push((s, -1.0));
            lp.le(down, -1.0);
        }
        lp.le(vec![(s, -1.0)], 0.0);
        lp.q[s] = 1.0;
        lp.tolerance = 1e-9;
        lp
    }

    /// The LP's least group mismatch at `c` (per design torque): above `SHORTFALL` it proves that no
    /// profile has a central difference `c` or below. The LP is over the flux boxes of
    /// [`Relaxation::boxes`] at `c` (rebuilt where they are narrower than `[0, cap]`, and the LP
    /// over `[0, cap]` tried as well when that one proves nothing); an empty box is a proof by itself (a shortfall of 1, the whole torque). `None` when the solver gives no
    /// answer (the LP always holds the zero profile's point, every coordinate 0 at zero flux, so
    /// that is no proof).
    fn shortfall(&self, c: f64) -> Option<f64> {
        let Some(boxes) = self.boxes(c) else { return Some(1.0) };
        let narrowed = boxes.iter().zip(&self.grid.cap).any(|((l, h), cap)| *l > 0.0 || *h < cap.max(0.0));
        let whole = || -> Option<f64> {
            let x = self.problem(c, &self.whole).solve_or_infeasible().ok()??;
            Some(x[x.len() - 1])
        };
        if !narrowed {
            return whole();
        }
        let parts: Vec<Part> = boxes
            .iter()
            .enumerate()
            .map(|(k, (l, h))| Part::new(self.grid, k, self.torque, self.smoothing, *l, *h))
            .collect();
        let x = self.problem(c, &parts).solve_or_infeasible().ok().flatten();
        match x.map(|x| x[x.len() - 1]) {
            Some(s) if s > SHORTFALL => Some(s),
            // Both relaxations are valid, and the whole-range one can be the tighter (the separable
            // model's `Phi²` coordinates are exact there, a box's rescaled ones are not): either
            // proof will do.
            narrow => match (narrow, whole()) {
                (Some(a), Some(b)) => Some(a.max(b)),
                (a, b) => a.or(b),
            },
        }
    }

    /// The largest slope bound in `[lo, hi]` proved infeasible, to `BISECTION_TOLERANCE` of `hi`
    /// (`hi` a true profile's central difference), or `None` if none was (the LP at `lo` is
    /// feasible); and the LPs solved. A bisection, whose trials go just either side of the root
    /// of the shortfall extrapolated from the last two proofs when that lies in the bracket (the
    /// shortfall is nearly linear in `c` there).
    pub fn bisect(&self, lo: f64, hi: f64) -> (Option<f64>, usize) {
        let tolerance = BISECTION_TOLERANCE;
        let (mut lo, mut hi) = (lo.max(0.0), hi);
        let mut lps = 0;
        let mut proofs: Vec<(f64, f64)> = Vec::new();
        if lo > 0.0 && lo < hi {
            lps += 1;
            match self.shortfall(lo) {
                Some(s) if s > SHORTFALL => proofs.push((lo, s)),
                _ => return (None, lps),
            }
        }
        while hi - lo > tolerance * hi && lps < 60 {
            let mut c = 0.5 * (lo + hi);
            if let [.., (c1, s1), (c2, s2)] = proofs[..] {
                if s1 > s2 {
                    let root = c2 + s2 * (c2 - c1) / (s1 - s2);
                    let (below, above) = (root * (1.0 - 0.3 * tolerance), root * (1.0 + 0.3 * tolerance));
                    if below > lo && below < hi {
                        c = below;
                    } else if above > lo && above < hi {
                        c = above;
                    }
                }
            }
            lps += 1;
            match self.shortfall(c) {
                Some(s) if s > SHORTFALL => {
                    lo = c;
                    proofs.push((c, s));
                }
                _ => hi = c,
            }
        }
        (proofs.last().map(|p| p.0), lps)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The polygon of `facets` holds every point it is made from, and a point well outside is not
    /// in it.
    #[test]
    fn facets_hold_their_points() {
        let mut pts: Vec<(f64, f64)> =
            (0..2000).map(|i| i as f64 / 1999.0).flat_map(|u| [(u, u * u), (u, (2.0 * u).min(1.0))]).collect();
        let keep = pts.clone();
        let f = facets(&mut pts, 0.0, 0.0);
        // The parabola's 2000 edges, merged where that moves the polygon out by 1e-5 at most.
        assert!(f.len() >= 3 && f.len() < 200, "{}", f.len());
        for p in keep {
            assert!(f.iter().all(|(a, b, h)| a * p.0 + b * p.1 <= h + 1e-12), "{p:?}");
        }
        for p in [(0.5, 0.2), (0.2, 0.5), (1.01, 1.0), (-0.01, 0.0)] {
            assert!(f.iter().any(|(a, b, h)| a * p.0 + b * p.1 > *h), "{p:?}");
        }
    }

    /// For the paper's separable model the link sets are nearly convex, and the relaxation is
    /// within 1.1 % of min-voltage's peak, the global minimum of this model (min-voltage also
    /// bounds every step, so the central differences' own minimum may lie a little below it). It is
    /// at least the convex problem's bound (`convex::peak_lower_bound`) less 0.2 % (the smoothing of
    /// the coordinate's growth at small flux, see [`growth`]), and well above it at a small torque (whose torque rows `Σ τ >= T~` let a group
    /// give more than the design torque).
    #[test]
    fn the_separable_bound_is_within_a_percent_of_the_separable_minimum() {
        let motor = vr_rs1410::rs1410();
        for (torque, samples) in [(170.0, 120), (60.0, 60)] {
            let grid = Grid::new(&motor, torque, 1.0, samples).unwrap();
            let start = super::super::voltage::feasible_start(&motor, &grid, torque).unwrap();
            let hi = super::super::voltage::central_difference(&start);
            let convex = super::super::convex::peak_lower_bound(&grid, torque, hi).unwrap();
            let convex = super::super::convex::peak_lower_bound(&grid, torque, convex).unwrap();
            let design = super::super::min_voltage(&motor, torque, 1.0, samples, &Default::default()).unwrap();
            let peak = super::super::voltage::central_difference(&design.flux_wb);
            let mut best = 0.0f64;
            for smoothing in SMOOTHINGS {
                let (bound, lps) = Relaxation::new(&grid, torque, smoothing).bisect(0.0, hi);
                let bound = bound.unwrap();
                assert!(bound <= peak, "{torque} N·m: bound {bound} above min-voltage's {peak}");
                assert!(lps < 30, "{lps} LPs");
                best = best.max(bound);
            }
            assert!(best >= 0.989 * peak, "{torque} N·m: bound {best}, min-voltage {peak}");
            assert!(best >= convex * (1.0 - 2e-3), "{torque} N·m: {best} vs {convex}");
        }
    }

    /// The range tables agree with a plain scan of the interpolation.
    #[test]
    fn ranges_match_a_scan() {
        let g: Vec<f64> = (0..=NODES).map(|m| ((m as f64) * 0.37).sin()).collect();
        let c = Coordinate::new(0.0, 2.0, g);
        assert!(c.range(0.5, 0.4).is_none() && c.range(2.1, 3.0).is_none());
        for (lo, hi) in [(0.0, 2.0), (0.1, 0.11), (0.3, 1.7), (-1.0, 0.5), (1.99, 3.0)] {
            let scan = (0..=100_000).map(|i| lo + (hi - lo) * i as f64 / 100_000.0).filter(|p| (0.0..=2.0).contains(p));
            let (a, b) = scan.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(c.at(p)), b.max(c.at(p))));
            match c.range(lo, hi) {
                // The scan misses the nodes by a little; the ranges must hold it.
                Some((l, h)) => {
                    assert!(l <= a && h >= b && a - l < 1e-3 && h - b < 1e-3, "{lo} {hi}: {l} {h} vs {a} {b}")
                }
                None => assert!(a.is_infinite(), "{lo} {hi}"),
            }
        }
    }
}
