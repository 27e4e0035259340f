//! The model: evaluation on the patches (flux state and current state), co-energy torque, the
//! [`MagneticModel`] implementation, and the cross-check with a torque table.

use alloc::vec::Vec;

use super::patches::{column, dcolumn, Patch};
use super::{table_err, TableData, TabulatedModel, TorqueCheck};
use crate::magnetics::{MagneticModel, PhaseLayout};
use crate::separable::TorqueCoefficient;
use crate::Result;

impl TabulatedModel {
    pub(super) fn compare_torque(&self, t: &TableData, aligned: f64, period: f64) -> Result<TorqueCheck> {
        let i_max = self.currents[self.ni - 1];
        let mut pairs = Vec::new();
        for r in &t.rows {
            if !(r.position.is_finite() && r.current_a.is_finite() && r.value.is_finite()) {
                return Err(table_err(&t.source, r.line, "a number is not finite"));
            }
            if r.current_a.abs() <= i_max * (1.0 + 1e-9) {
                let x = (r.position - aligned).rem_euclid(period);
                pairs.push((self.torque_at_current(x, r.current_a.abs()), r.value));
            }
        }
        if pairs.is_empty() {
            return Err(table_err(
                &t.source,
                0,
                format!("no torque rows within the flux map's currents (up to {i_max} A)"),
            ));
        }
        let scale = pairs.iter().map(|p| p.1.abs()).fold(0.0, f64::max).max(1e-300);
        let stats = |sign: f64| {
            let (mut s2, mut mx) = (0.0, 0.0f64);
            for (m, v) in &pairs {
                let d = m - sign * v;
                s2 += d * d;
                mx = mx.max(d.abs());
            }
            ((s2 / pairs.len() as f64).sqrt(), mx)
        };
        let (plus, minus) = (stats(1.0), stats(-1.0));
        let (sign_flipped, (rms, mx)) = if minus.0 < plus.0 { (true, minus) } else { (false, plus) };
        Ok(TorqueCheck {
            points: pairs.len(),
            rms_percent: 100.0 * rms / scale,
            max_percent: 100.0 * mx / scale,
            sign_flipped,
        })
    }

    /// What building the model noted (end point dropped, table mirrored, half folded, ...).
    pub fn warnings(&self) -> &[String] {
        &self.warnings
    }
    /// The comparison with the tool's own torque table, if one was given.
    pub fn torque_check(&self) -> Option<&TorqueCheck> {
        self.torque_check.as_ref()
    }
    /// Positions and currents of the grid (after folding, mirroring and the implied 0 A row).
    pub fn grid_size(&self) -> (usize, usize) {
        (self.nx, self.ni)
    }
    /// The tabulated currents (A), from 0.
    pub fn table_currents(&self) -> &[f64] {
        &self.currents
    }
    /// Model position (from alignment) of grid node `a`.
    pub fn node_position(&self, a: usize) -> f64 {
        (self.theta0 + a as f64 / self.inv_htheta) / self.k
    }
    /// The tabulated flux (Wb) at node `a` (position) and `b` (current).
    pub fn node_flux(&self, a: usize, b: usize) -> f64 {
        self.nodes[a * self.ni + b]
    }
    /// The smallest flux the top current reaches over positions (Wb): up to it, every position is
    /// inside the data.
    pub fn max_table_flux(&self) -> f64 {
        self.min_top_flux
    }
    /// The largest flux of the table (Wb), at alignment and the top current.
    pub fn peak_table_flux(&self) -> f64 {
        self.max_top_flux
    }

    /// Cell along position: index `a` and fraction `s`.
    #[inline]
    pub(super) fn locate_x(&self, x: f64) -> (usize, f64) {
        let u = (self.k * x - self.theta0) * self.inv_htheta;
        let n = self.nx as f64;
        // u / n as a product: the nodes cover 2π exactly, so 1 / n is hθ / 2π.
        let w = u - crate::math::floor_fast(u * self.inv_nx) * n;
        let a = (w as usize).min(self.nx - 1);
        (a, (w - a as f64).clamp(0.0, 1.0))
    }

    /// The cell along current holding `i >= 0` (the top cell above the table): by one product when
    /// the currents are equally spaced (then checked against the neighbouring nodes), else a search.
    #[inline(always)]
    fn current_cell(&self, i: f64) -> usize {
        let top = self.ni - 1;
        if self.inv_di > 0.0 {
            let mut b = ((i * self.inv_di) as usize).min(top - 1);
            if b > 0 && self.currents[b] > i {
                b -= 1;
            } else if b + 1 < top && self.currents[b + 1] <= i {
                b += 1;
            }
            b
        } else {
            (self.currents.partition_point(|c| *c <= i).max(1) - 1).min(top - 1)
        }
    }

    /// The cell along current holding `i >= 0` at position `x` (the top cell above the table), the
    /// fraction `t` of the way through it, and the current beyond the table's top (`<= 0` inside).
    #[inline]
    pub(super) fn patch_at_current(&self, x: f64, i: f64) -> (Patch, f64, f64) {
        let (a, s) = self.locate_x(x);
        let top = self.ni - 1;
        let b = self.current_cell(i);
        let hi = self.currents[b + 1] - self.currents[b];
        (Patch::new(&self.cells[a * top + b], s, hi), (i - self.currents[b]) / hi, i - self.currents[top])
    }

    /// Torque (co-energy derivative) at position `x` and current `i`, without inversion.
    pub fn torque_at_current(&self, x: f64, i: f64) -> f64 {
        let (patch, t, beyond) = self.patch_at_current(x, i.abs());
        let wco_s = if beyond <= 0.0 { patch.coenergy(t).1 } else { patch.beyond(beyond).3 };
        wco_s * self.dsdx
    }

    /// `(i, ∂i/∂Phi, W, T)` at `(x, Phi)`.
    #[inline]
    pub fn evaluate(&self, x: f64, phi: f64) -> (f64, f64, f64, f64) {
        let f = phi.abs();
        let (at, i) = self.find(x, f);
        (i.copysign(phi), self.slope_at(&at, f), f * i - self.coenergy_at(&at, f), self.torque_at(&at, f))
    }

    /// Phase `j`'s cell row and fraction at motor position `x` for each phase of `layout` in turn,
    /// into `each(j, a, s)`: phase 0's fraction for all when the shift is a whole number of cells.
    #[inline(always)]
    fn each_phase(&self, x: f64, layout: &PhaseLayout, n: usize, mut each: impl FnMut(usize, usize, f64)) {
        match self.shift_cells(layout.shift) {
            Some(c) => {
                let (mut a, s) = self.locate_x(x);
                for j in 0..n {
                    if j > 0 {
                        a = self.cell_on(a, c);
                    }
                    each(j, a, s);
                }
            }
            None => {
                for j in 0..n {
                    let (a, s) = self.locate_x(x + j as f64 * layout.shift);
                    each(j, a, s);
                }
            }
        }
    }
}

impl TabulatedModel {
    /// The flux carrying current `i` at cell row `a`, fraction `s` ([`MagneticModel::flux_at_current`]).
    #[inline(always)]
    fn flux_at_cell(&self, a: usize, s: f64, i: f64) -> f64 {
        if !i.is_finite() {
            return f64::NAN;
        }
        let (f, top) = (i.abs(), self.ni - 1);
        let b = self.current_cell(f);
        let cn = column(&self.cells[a * top + b], s);
        let hi = self.currents[b + 1] - self.currents[b];
        let beyond = f - self.currents[top];
        let phi = if beyond <= 0.0 {
            let t = (f - self.currents[b]) / hi;
            cn[0] + t * (cn[1] + t * (cn[2] + t * cn[3]))
        } else {
            // The linear extension: the top flux and slope.
            cn[0] + cn[1] + cn[2] + cn[3] + beyond * (cn[1] + 2.0 * cn[2] + 3.0 * cn[3]) / hi
        };
        phi.copysign(i)
    }

    /// [`MagneticModel::flux_at_current`] of every phase of `layout` at motor position `x` (phase `j`
    /// at `x + j layout.shift`) carrying `current`, into `flux`: the position's cell found once for
    /// all phases when the shift is a whole number of cells (a flux-map drive's observer, every
    /// period). No inversion: the table gives the flux of a current directly.
    pub fn fluxes_at_currents(&self, x: f64, layout: &PhaseLayout, current: &[f64], flux: &mut [f64]) {
        let n = flux.len().min(current.len());
        self.each_phase(x, layout, n, |j, a, s| flux[j] = self.flux_at_cell(a, s, current[j]));
    }
}

impl MagneticModel for TabulatedModel {
    fn current(&self, x: f64, phi: f64) -> f64 {
        self.find(x, phi.abs()).1.copysign(phi)
    }
    fn dcurrent_dflux(&self, x: f64, phi: f64) -> f64 {
        let (at, _) = self.find(x, phi.abs());
        self.slope_at(&at, phi.abs())
    }
    fn torque(&self, x: f64, phi: f64) -> f64 {
        let (at, _) = self.find(x, phi.abs());
        self.torque_at(&at, phi.abs())
    }
    fn energy(&self, x: f64, phi: f64) -> f64 {
        self.evaluate(x, phi).2
    }
    fn flux_at_current(&self, x: f64, i: f64) -> f64 {
        let (a, s) = self.locate_x(x);
        self.flux_at_cell(a, s, i)
    }
    fn currents_and_torque(&self, x: f64, layout: &PhaseLayout, flux: &[f64], current: &mut [f64]) -> f64 {
        let mut torque = 0.0;
        let n = flux.len().min(current.len());
        self.each_phase(x, layout, n, |j, a, s| {
            let f = flux[j].abs();
            let (at, i) = self.find_at(a, s, f);
            current[j] = i.copysign(flux[j]);
            torque += self.torque_at(&at, f);
        });
        torque
    }
    fn currents(&self, x: f64, layout: &PhaseLayout, flux: &[f64], current: &mut [f64]) {
        let n = flux.len().min(current.len());
        self.each_phase(x, layout, n, |j, a, s| {
            current[j] = self.find_at(a, s, flux[j].abs()).1.copysign(flux[j]);
        });
    }
    fn current_limit_a(&self) -> Option<f64> {
        Some(self.currents[self.ni - 1])
    }
    fn as_tabulated(&self) -> Option<&TabulatedModel> {
        Some(self)
    }
}

impl TorqueCoefficient for TabulatedModel {
    /// The small-flux limit `lim T / Phi² = -1/2 d(∂i/∂Phi at 0)/dx`: exact for the unsaturated motor,
    /// an approximation once the iron saturates (the torque of a tabulated model is not `Phi² h(x)`).
    fn torque_coefficient(&self, x: f64) -> f64 {
        let (a, s) = self.locate_x(x);
        let c = &self.cells[a * (self.ni - 1)];
        let hi = self.currents[1];
        let l = column(c, s)[1] / hi;
        let l_x = dcolumn(c, s)[1] / hi * self.dsdx;
        0.5 * l_x / (l * l)
    }
}

#[cfg(test)]
mod tests {
    use super::super::testdata::*;
    use super::super::*;
    use crate::conformance;
    use crate::MagneticModel;

    #[test]
    fn passes_the_conformance_kit_and_reproduces_the_table() {
        let m = TabulatedModel::from_table(&data(rows(24, 21, false)), P6, Alignment::At(0.0), None).unwrap();
        conformance::check(
            &m,
            P6,
            m.peak_table_flux() * 1.1,
            &conformance::ConformanceOptions { derivative_tolerance: 2e-5, ..Default::default() },
        )
        .unwrap();
        for r in rows(24, 21, false) {
            let phi = m.flux_at_current(r.position, r.current_a);
            assert!((phi - r.value).abs() < 1e-12, "{r:?}: {phi}");
            let i = m.current(r.position, r.value);
            assert!((i - r.current_a).abs() < 1e-9, "{r:?}: {i}");
        }
    }
}
