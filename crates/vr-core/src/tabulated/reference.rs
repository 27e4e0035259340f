//! The model's evaluation written out plainly, for the tests: the bicubic patch summed term by term
//! (`Phi = Σ C[m][n] s^m t^n`), the cell found by a scan of its cells, the inversion by bisection
//! to the last bit, and the co-energy and torque from their own sums. The fast paths (the flux bins,
//! the cell checks against a cubic's ends, Newton from hints, the phases' shared cells, the
//! stepper's kept evaluations) must agree with it to rounding.

use super::TabulatedModel;
use crate::MagneticModel;

impl TabulatedModel {
    /// Cell row `a` and fraction `s` at `x`, by a plain remainder.
    fn ref_locate(&self, x: f64) -> (usize, f64) {
        let n = self.nx as f64;
        let u = (self.k * x - self.theta0) * self.inv_htheta;
        let w = u - crate::math::floor(u / n) * n;
        let a = (crate::math::floor(w) as usize).min(self.nx - 1);
        (a, (w - a as f64).clamp(0.0, 1.0))
    }

    fn ref_cell(&self, a: usize, b: usize) -> &super::patches::Cell {
        &self.cells[a * (self.ni - 1) + b]
    }

    /// `Σ C[m][n] d^p/dt^p (t^n) d^q/ds^q (s^m)` of cell `(a, b)`.
    fn ref_sum(&self, a: usize, b: usize, s: f64, t: f64, p: u32, q: u32) -> f64 {
        let c = self.ref_cell(a, b);
        let pow = |x: f64, k: i64, d: u32| -> f64 {
            // d^d/dx^d x^k
            let mut coef = 1.0;
            for j in 0..d as i64 {
                coef *= (k - j) as f64;
            }
            if k < d as i64 {
                0.0
            } else {
                coef * x.powi((k - d as i64) as i32)
            }
        };
        let mut v = 0.0;
        for m in 0..4 {
            for n in 0..4 {
                v += c[4 * m + n] * pow(t, n as i64, p) * pow(s, m as i64, q);
            }
        }
        v
    }

    /// Co-energy below `t` in cell `(a, b)` and its `s`-derivative (`q = 0, 1`).
    fn ref_coenergy(&self, a: usize, b: usize, s: f64, t: f64, q: u32) -> f64 {
        let c = self.ref_cell(a, b);
        let hi = self.currents[b + 1] - self.currents[b];
        let mut v = 0.0;
        for m in 0..4usize {
            let sm = match q {
                0 => s.powi(m as i32),
                _ if m == 0 => 0.0,
                _ => m as f64 * s.powi(m as i32 - 1),
            };
            let mut inner = c[16 + m];
            for n in 0..4 {
                inner += hi * c[4 * m + n] * t.powi(n as i32 + 1) / (n + 1) as f64;
            }
            v += sm * inner;
        }
        v
    }

    /// `(i, ∂i/∂Phi, W, T)` at `(x, Phi)`, plainly.
    pub(super) fn ref_evaluate(&self, x: f64, phi: f64) -> (f64, f64, f64, f64) {
        let (a, s) = self.ref_locate(x);
        let f = phi.abs();
        let top = self.ni - 1;
        let mut b = 0;
        while b + 1 < top && self.ref_sum(a, b, s, 1.0, 0, 0) < f {
            b += 1;
        }
        let hi = self.currents[b + 1] - self.currents[b];
        let p1 = self.ref_sum(a, b, s, 1.0, 0, 0);
        let (i, didphi, wco, wco_s) = if b + 1 == top && f > p1 {
            let l = self.ref_sum(a, b, s, 1.0, 1, 0) / hi;
            let (p1_s, l_s) = (self.ref_sum(a, b, s, 1.0, 0, 1), self.ref_sum(a, b, s, 1.0, 1, 1) / hi);
            let e = (f - p1) / l;
            let (w1, w1_s) = (self.ref_coenergy(a, b, s, 1.0, 0), self.ref_coenergy(a, b, s, 1.0, 1));
            (self.currents[top] + e, 1.0 / l, w1 + p1 * e + 0.5 * l * e * e, w1_s + p1_s * e + 0.5 * l_s * e * e)
        } else {
            let (mut lo, mut up) = (0.0f64, 1.0f64);
            for _ in 0..200 {
                let mid = 0.5 * (lo + up);
                if mid <= lo || mid >= up {
                    break;
                }
                if self.ref_sum(a, b, s, mid, 0, 0) < f {
                    lo = mid;
                } else {
                    up = mid;
                }
            }
            let t = 0.5 * (lo + up);
            (
                self.currents[b] + hi * t,
                hi / self.ref_sum(a, b, s, t, 1, 0),
                self.ref_coenergy(a, b, s, t, 0),
                self.ref_coenergy(a, b, s, t, 1),
            )
        };
        (i.copysign(phi), didphi, f * i - wco, wco_s * self.dsdx)
    }

    /// The flux at `(x, i)`, plainly.
    pub(super) fn ref_flux(&self, x: f64, i: f64) -> f64 {
        let (a, s) = self.ref_locate(x);
        let (f, top) = (i.abs(), self.ni - 1);
        let mut b = 0;
        while b + 1 < top && self.currents[b + 1] <= f {
            b += 1;
        }
        let hi = self.currents[b + 1] - self.currents[b];
        let phi = if f <= self.currents[top] {
            self.ref_sum(a, b, s, (f - self.currents[b]) / hi, 0, 0)
        } else {
            self.ref_sum(a, b, s, 1.0, 0, 0) + (f - self.currents[top]) * self.ref_sum(a, b, s, 1.0, 1, 0) / hi
        };
        phi.copysign(i)
    }
}

#[cfg(test)]
mod tests {
    use alloc::string::String;
    use alloc::vec::Vec;

    use super::super::{Alignment, ConstantSpeedTabulated, TableData, TableRow};
    use super::*;
    use crate::magnetics::PhaseLayout;
    use crate::Kernel;

    /// A flux map file of the formats the CLI reads (position in degrees, current, flux), its
    /// period, and its phases.
    fn load(text: &str, teeth: f64) -> TabulatedModel {
        let mut rows = Vec::new();
        for (k, line) in text.lines().enumerate().skip(1) {
            let v: Vec<f64> = line.split(',').map(|c| c.trim().parse().unwrap()).collect();
            rows.push(TableRow { position: v[0].to_radians(), current_a: v[1], value: v[2], line: k + 1 });
        }
        let data = TableData {
            source: String::from("test.csv"),
            rows,
            position_scale: core::f64::consts::PI / 180.0,
            notes: Vec::new(),
        };
        TabulatedModel::from_table(&data, 2.0 * core::f64::consts::PI / teeth, Alignment::At(0.0), None).unwrap()
    }

    /// The shipped 8/6 map, FEA-like quirky ones (currents that differ between positions, so not
    /// equally spaced after grouping; a flat, noisy, repaired top; a 12/8 with its end row off),
    /// and a synthetic one whose phase shift is not a whole number of cells (6.25).
    fn tables() -> Vec<(&'static str, TabulatedModel, usize)> {
        let synthetic = TabulatedModel::from_table(
            &super::super::testdata::data(super::super::testdata::rows(24, 9, false)),
            super::super::testdata::P6,
            Alignment::At(0.0),
            None,
        )
        .unwrap();
        alloc::vec![
            ("8/6", load(include_str!("../../../../examples/motors/srm-8-6-fluxmap.csv"), 6.0), 4),
            (
                "8/6 noisy current",
                load(include_str!("../../../../tests/data/quirks/srm-8-6-noisy-current-fluxmap.csv"), 6.0),
                4,
            ),
            (
                "8/6 flat noisy",
                load(include_str!("../../../../tests/data/quirks/srm-8-6-flat-noisy-fluxmap.csv"), 6.0),
                4
            ),
            ("12/8 end row", load(include_str!("../../../../tests/data/quirks/srm-12-8-end-row-fluxmap.csv"), 8.0), 3),
            ("synthetic 24 x 9, 5 phases", synthetic, 5),
        ]
    }

    /// Within rounding of the larger of the two and `scale`.
    fn close(a: f64, b: f64, scale: f64) -> bool {
        (a - b).abs() <= 1e-12 * (scale + a.abs().max(b.abs()))
    }

    proptest::proptest! {
        #![proptest_config(proptest::prelude::ProptestConfig::with_cases(400))]
        #[test]
        fn the_fast_evaluation_is_the_plain_one_to_rounding(
            ux in -2.0f64..3.0, uf in -1.3f64..1.3, ui in -1.2f64..1.2, uj in 0.0f64..1.0
        ) {
            for (name, m, phases) in tables() {
                let period = 2.0 * core::f64::consts::PI / m.k;
                let (x, phi) = (ux * period, uf * m.peak_table_flux());
                let (i_top, flux_top) = (m.table_currents()[m.ni - 1], m.peak_table_flux());
                let torque_top = (0..64).map(|k| m.torque(k as f64 * period / 64.0, flux_top).abs()).fold(0.0, f64::max);
                let want = m.ref_evaluate(x, phi);
                let got = m.evaluate(x, phi);
                proptest::prop_assert!(close(got.0, want.0, i_top), "{name} current at {x} {phi}: {got:?} vs {want:?}");
                proptest::prop_assert!(close(got.1, want.1, 0.0), "{name} slope at {x} {phi}: {got:?} vs {want:?}");
                proptest::prop_assert!(close(got.2, want.2, flux_top * i_top), "{name} energy at {x} {phi}: {got:?} vs {want:?}");
                proptest::prop_assert!(close(got.3, want.3, torque_top), "{name} torque at {x} {phi}: {got:?} vs {want:?}");
                proptest::prop_assert!(close(m.current(x, phi), want.0, i_top));
                proptest::prop_assert!(close(m.torque(x, phi), want.3, torque_top));
                proptest::prop_assert!(close(m.dcurrent_dflux(x, phi), want.1, 0.0));
                proptest::prop_assert!(close(m.energy(x, phi), want.2, flux_top * i_top));
                let i = ui * i_top;
                proptest::prop_assert!(close(m.flux_at_current(x, i), m.ref_flux(x, i), flux_top), "{name} flux at {x} {i}");
                // All phases at once (the phases' shared cells when the shift is whole cells).
                let layout = PhaseLayout::new(phases, period);
                let flux: Vec<f64> = (0..phases).map(|j| phi * (1.0 - 0.3 * j as f64 * uj)).collect();
                let mut cur = alloc::vec![0.0; phases];
                let total = m.currents_and_torque(x, &layout, &flux, &mut cur);
                let mut t_want = 0.0;
                for (j, f) in flux.iter().enumerate() {
                    let w = m.ref_evaluate(x + j as f64 * layout.shift, *f);
                    proptest::prop_assert!(close(cur[j], w.0, i_top), "{name} phase {j} at {x}: {} vs {}", cur[j], w.0);
                    t_want += w.3;
                }
                proptest::prop_assert!(close(total, t_want, phases as f64 * torque_top), "{name} torque {total} vs {t_want}");
                // The fluxes of all phases' currents at once (the observer's), against the plain flux.
                let currents: Vec<f64> = (0..phases).map(|j| i * (1.0 - 0.4 * j as f64 * uj)).collect();
                let mut fl = alloc::vec![0.0; phases];
                m.fluxes_at_currents(x, &layout, &currents, &mut fl);
                for j in 0..phases {
                    let want = m.ref_flux(x + j as f64 * layout.shift, currents[j]);
                    proptest::prop_assert!(close(fl[j], want, flux_top), "{name} phase {j} flux at {x}: {} vs {want}", fl[j]);
                }
            }
        }
    }

    #[test]
    fn currents_from_hints_are_the_plain_evaluation() {
        // A controller's calls: positions moving on, fluxes moving smoothly, jumping (a new set
        // point), through zero, negative and beyond the table, each phase from its last cell;
        // against the plain evaluation, to rounding.
        for (name, m, phases) in tables() {
            let period = 2.0 * core::f64::consts::PI / m.k;
            let layout = PhaseLayout::new(phases, period);
            let (i_top, top) = (m.table_currents()[m.ni - 1], m.peak_table_flux());
            let mut hints = alloc::vec![super::super::CellHint::default(); phases];
            let mut cur = alloc::vec![0.0; phases];
            for k in 0..600 {
                let x = -0.4 * period + 0.0021 * period * k as f64;
                let flux: Vec<f64> = (0..phases)
                    .map(|j| {
                        let smooth = 1.15 * top * ((k + 40 * j) as f64 * 0.013).sin();
                        if k % 97 == j {
                            -0.5 * smooth
                        } else {
                            smooth
                        }
                    })
                    .collect();
                m.currents_near(x, &layout, &flux, &mut hints, &mut cur);
                for j in 0..phases {
                    let want = m.ref_evaluate(x + j as f64 * layout.shift, flux[j]).0;
                    assert!(close(cur[j], want, i_top), "{name} phase {j} at {x}, {}: {} vs {want}", flux[j], cur[j]);
                }
            }
        }
    }

    #[test]
    fn the_steppers_kept_evaluations_are_the_plain_ones() {
        // The stepper's currents and torque at each step's start (from the end stage's cell), at the
        // Simpson midpoints (from the midpoint stages' cells) and at a sample (`currents_and_torque`)
        // against the plain evaluation at the same position and flux, under voltages that drive
        // every phase up through saturation, beyond the table, and down through zero.
        for (name, m, phases) in tables() {
            let period = 2.0 * core::f64::consts::PI / m.k;
            let layout = PhaseLayout::new(phases, period);
            let (w, h) = (30.0, 2e-6);
            // The stepper's positions against the plain one's: the same, to rounding.
            let mut fast = ConstantSpeedTabulated::new(&m, &layout, 0.5, 0.1, w);
            // The same, its samples taken by `sample` (kept for the next step): the same steps to
            // the bit, and the sample's slope and torques against the plain ones.
            let mut kept = fast.clone();
            let (mut flux_k, mut cur_k, mut applied_k, mut mid_k) = (
                alloc::vec![0.0; phases],
                alloc::vec![0.0; phases],
                alloc::vec![0.0; phases],
                alloc::vec![0.0; phases],
            );
            let mut flux = alloc::vec![0.0; phases];
            let (mut cur, mut applied, mut mid_cur) =
                (alloc::vec![0.0; phases], alloc::vec![0.0; phases], alloc::vec![0.0; phases]);
            let i_top = m.table_currents()[m.ni - 1];
            let mut worst = [0.0f64; 3];
            let mut worst_slope = 0.0f64;
            let mut beyond = false;
            for k in 0..6000 {
                let v: Vec<f64> = (0..phases)
                    .map(|j| 300.0 * (2.0 * core::f64::consts::PI * k as f64 / 1800.0 + j as f64).sin().signum())
                    .collect();
                let x = fast.position();
                let start = flux.clone();
                let torque = fast.substep(&mut flux, |j, _| v[j], h, &mut cur, &mut applied);
                let torque_k = kept.substep(&mut flux_k, |j, _| v[j], h, &mut cur_k, &mut applied_k);
                let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(torque.to_bits(), torque_k.to_bits(), "{name} step {k}");
                assert_eq!((bits(&flux), bits(&cur)), (bits(&flux_k), bits(&cur_k)), "{name} step {k}");
                let (mut t_want, mut t_abs) = (0.0, 0.0);
                for j in 0..phases {
                    let e = m.ref_evaluate(x + j as f64 * layout.shift, start[j]);
                    worst[0] = worst[0].max((cur[j] - e.0).abs() / (i_top + e.0.abs()));
                    t_want += e.3;
                    t_abs += e.3.abs();
                    beyond |= cur[j].abs() > i_top;
                }
                worst[1] = worst[1].max((torque - t_want).abs() / (t_abs + 1.0));
                // The midpoint of the step before this one, at a flux between its ends.
                let t_k = kept.previous_midpoint(&start, &mut mid_k);
                if let Some(t) = fast.previous_midpoint(&start, &mut mid_cur) {
                    assert_eq!(Some(t.to_bits()), t_k.map(f64::to_bits), "{name} step {k}");
                    let xm = x - 0.5 * w * h;
                    let (mut t_want, mut t_abs) = (0.0, 0.0);
                    for j in 0..phases {
                        let e = m.ref_evaluate(xm + j as f64 * layout.shift, start[j]);
                        worst[0] = worst[0].max((mid_cur[j] - e.0).abs() / (i_top + e.0.abs()));
                        t_want += e.3;
                        t_abs += e.3.abs();
                    }
                    worst[2] = worst[2].max((t - t_want).abs() / (t_abs + 1.0));
                }
                let mut sample = alloc::vec![0.0; phases];
                let t_sample = fast.currents_and_torque(&flux, &mut sample);
                let (mut t_want, mut t_abs) = (0.0, 0.0);
                for j in 0..phases {
                    let e = m.ref_evaluate(fast.position() + j as f64 * layout.shift, flux[j]);
                    worst[0] = worst[0].max((sample[j] - e.0).abs() / (i_top + e.0.abs()));
                    t_want += e.3;
                    t_abs += e.3.abs();
                }
                worst[1] = worst[1].max((t_sample - t_want).abs() / (t_abs + 1.0));
                if k % 3 == 0 {
                    let mut sample_k = alloc::vec![0.0; phases];
                    assert_eq!(kept.sample(&flux_k, &mut sample_k).to_bits(), t_sample.to_bits(), "{name} step {k}");
                    assert_eq!(bits(&sample_k), bits(&sample), "{name} step {k}");
                    for (j, &phi) in flux.iter().enumerate() {
                        let xj = kept.position() + j as f64 * layout.shift;
                        let e = m.ref_evaluate(xj, phi);
                        let (slope, tq) = kept.sample_slope_torque(j, phi).unwrap();
                        worst_slope = worst_slope.max((slope - e.1).abs() / e.1.abs());
                        worst[1] = worst[1].max((tq - e.3).abs() / (e.3.abs() + 1.0));
                        // A flux nearby (the expected-ripple figure's band) and one far off.
                        for f in [phi * 0.97 + 1e-4, 0.3 * phi] {
                            let e = m.ref_evaluate(xj, f);
                            let tq = kept.sample_torque_at(j, f).unwrap();
                            worst[1] = worst[1].max((tq - e.3).abs() / (e.3.abs() + 1.0));
                        }
                        assert!(kept.sample_slope_torque(j, phi + 1e-9).is_none());
                    }
                }
            }
            assert!(beyond, "{name}: the run reaches beyond the table");
            // Relative to the size of the currents and torques (the voltages drive the currents far
            // beyond the table, to hundreds of amperes); the stepper's Newton stops after a step
            // below 1e-7 of the cell, so its fraction is within about 1e-14 of the root, which a
            // steep repaired table (`flat noisy`) turns into about 2e-12 of its torque.
            assert!(worst[0] < 1e-13 && worst[1] < 1e-11 && worst[2] < 1e-11, "{name}: worst {worst:?}");
            assert!(worst_slope < 1e-11, "{name}: the sample's slope {worst_slope:e} off");
        }
    }

    /// `N` phases of `m` stepped by [`Kernel::substep`] and by [`Kernel::substep_fixed`] side by
    /// side under switching voltages and steps of changing length (as a drive's PWM segments are):
    /// the largest difference of any figure (none expected: the same arithmetic), and the worst
    /// start current against the plain evaluation relative to the table's top current.
    fn fixed_against_general<const N: usize>(m: &TabulatedModel) -> (f64, f64) {
        let period = 2.0 * core::f64::consts::PI / m.k;
        let layout = PhaseLayout::new(N, period);
        let w = 30.0;
        let mut general = ConstantSpeedTabulated::new(m, &layout, 0.5, 0.1, w);
        let mut fixed = general.clone();
        let (mut fg, mut ff) = (alloc::vec![0.0; N], [0.0; N]);
        let (mut cg, mut ag, mut cf, mut af) = (alloc::vec![0.0; N], alloc::vec![0.0; N], [0.0; N], [0.0; N]);
        let (mut mg, mut mf) = (alloc::vec![0.0; N], [0.0; N]);
        let i_top = m.table_currents()[m.ni - 1];
        let (mut differ, mut worst) = (0.0f64, 0.0f64);
        for k in 0..4000 {
            // Nine segments a 50 µs period, of unequal lengths; each phase switches twice a period.
            let h = 1e-6 * (3.0 + (k % 9) as f64 * 0.5);
            let v: Vec<f64> = (0..N)
                .map(|j| 300.0 * (2.0 * core::f64::consts::PI * k as f64 / 1800.0 + j as f64).sin().signum())
                .collect();
            let x = general.position();
            let start = fg.clone();
            let tg = general.substep(&mut fg, |j, _| v[j], h, &mut cg, &mut ag);
            let tf = fixed.substep_fixed(&mut ff, |j, _| v[j], h, &mut cf, &mut af);
            differ = differ.max((tg - tf).abs());
            for j in 0..N {
                differ = differ.max((fg[j] - ff[j]).abs()).max((cg[j] - cf[j]).abs()).max((ag[j] - af[j]).abs());
                let e = m.ref_evaluate(x + j as f64 * layout.shift, start[j]);
                worst = worst.max((cg[j] - e.0).abs() / (i_top + e.0.abs()));
            }
            let mid: [f64; N] = core::array::from_fn(|j| start[j]);
            let (a, b) = (general.previous_midpoint(&mid, &mut mg), fixed.previous_midpoint_fixed(&mid, &mut mf));
            differ = differ.max((a.unwrap_or(0.0) - b.unwrap_or(0.0)).abs());
            for j in 0..N {
                differ = differ.max((mg[j] - mf[j]).abs());
            }
        }
        (differ, worst)
    }

    #[test]
    fn the_fixed_phase_substep_is_the_general_one_to_the_bit_under_changing_steps() {
        // The drive's three- and four-phase loops take `substep_fixed`; its stage guesses (the
        // midpoint's from the last step's, the end's from the start's and the midpoint's) must
        // leave every figure as the general path's, and the currents at rounding of the plain
        // evaluation, when the steps change length from one to the next.
        for (name, m, phases) in tables() {
            let (differ, worst) = match phases {
                3 => fixed_against_general::<3>(&m),
                4 => fixed_against_general::<4>(&m),
                _ => continue,
            };
            assert!(differ == 0.0, "{name}: the fixed path differs by {differ:e}");
            assert!(worst < 1e-13, "{name}: worst start current {worst:e} of the top");
        }
    }
}
