//! A virtual locked-rotor test bench (Section VI) for any magnetic model.

use super::{bad, FluxRow, TorqueRow};
use crate::magnetics::MagneticModel;
use crate::Result;

/// A virtual locked-rotor test bench: the experiments of Section VI made from any model.
#[derive(Debug, Clone, PartialEq)]
pub struct CampaignOptions {
    /// Blocked positions of the flux experiment, evenly over one step.
    pub flux_positions: usize,
    /// Blocked positions of the torque experiment, evenly over one step.
    pub torque_positions: usize,
    /// DC currents of the torque experiment (A).
    pub currents_a: Vec<f64>,
    /// Amplitude of the sinusoidal voltage (V).
    pub voltage_amplitude_v: f64,
    /// When set, the amplitude at each position is turned so that the current peaks at this value
    /// (A) instead: the flux experiment of a saturating motor, which a fixed amplitude drives far past
    /// its rating at the unaligned positions and barely into saturation at alignment.
    pub peak_current_a: Option<f64>,
    /// Its frequency (Hz).
    pub frequency_hz: f64,
    /// Sample rate of the recording (Hz).
    pub sample_rate_hz: f64,
    /// Whole periods recorded.
    pub periods_recorded: usize,
    /// Periods run before recording, to settle.
    pub settle_periods: usize,
    /// Voltage noise, rms (V).
    pub voltage_noise_v: f64,
    /// Current noise, rms (A).
    pub current_noise_a: f64,
    /// Current-sensor offset (A).
    pub current_offset_a: f64,
    /// Torque noise: absolute rms (N·m or N) plus a relative part.
    pub torque_noise: (f64, f64),
    /// Seed of the noise.
    pub seed: u64,
}

impl Default for CampaignOptions {
    /// The shape of the shared RS-1410 campaigns: 24 positions, 20 Hz, 120 V, 10 kHz, 3 periods;
    /// 48 torque positions at 2.5, 5, 7.5, 10 A; noise 0.2 V, 0.01 A, offset 0.004 A, 0.2 N·m + 0.5 %.
    fn default() -> Self {
        CampaignOptions {
            flux_positions: 24,
            torque_positions: 48,
            currents_a: vec![2.5, 5.0, 7.5, 10.0],
            voltage_amplitude_v: 120.0,
            peak_current_a: None,
            frequency_hz: 20.0,
            sample_rate_hz: 10_000.0,
            periods_recorded: 3,
            settle_periods: 2,
            voltage_noise_v: 0.2,
            current_noise_a: 0.01,
            current_offset_a: 0.004,
            torque_noise: (0.2, 0.005),
            seed: 1,
        }
    }
}

/// Most blocked positions of an experiment.
pub const MAX_POSITIONS: usize = 10_000;
/// Most samples of a flux experiment (recorded and settling).
pub const MAX_SAMPLES: usize = 50_000_000;

/// One RK4 step of `dPhi/dt = f(Phi, t)`.
fn rk4_step(f: &impl Fn(f64, f64) -> f64, phi: &mut f64, t: &mut f64, h: f64) {
    let k1 = f(*phi, *t);
    let k2 = f(*phi + 0.5 * h * k1, *t + 0.5 * h);
    let k3 = f(*phi + 0.5 * h * k2, *t + 0.5 * h);
    let k4 = f(*phi + h * k3, *t + h);
    *phi += h / 6.0 * (k1 + 2.0 * (k2 + k3) + k4);
    *t += h;
}

/// Make both experiments from `model` with tooth period `period` and resistance `resistance_ohm`.
pub fn campaign<M: MagneticModel>(
    model: &M,
    period: f64,
    resistance_ohm: f64,
    o: &CampaignOptions,
) -> Result<(Vec<FluxRow>, Vec<TorqueRow>)> {
    campaign_with_progress(model, period, resistance_ohm, o, &mut |_| {})
}

/// [`campaign`], calling `progress` with the fraction of the flux experiment done after each position.
pub fn campaign_with_progress<M: MagneticModel>(
    model: &M,
    period: f64,
    resistance_ohm: f64,
    o: &CampaignOptions,
    progress: &mut dyn FnMut(f64),
) -> Result<(Vec<FluxRow>, Vec<TorqueRow>)> {
    for (f, v) in [
        ("resistance_ohm", resistance_ohm),
        ("voltage_amplitude_v", o.voltage_amplitude_v),
        ("frequency_hz", o.frequency_hz),
        ("sample_rate_hz", o.sample_rate_hz),
        ("period", period),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(bad(f, v, "a positive finite number"));
        }
    }
    if let Some(ip) = o.peak_current_a {
        if !(ip.is_finite() && ip > 0.0) {
            return Err(bad("peak_current_a", ip, "a positive current in A"));
        }
    }
    if o.flux_positions < 3 || o.periods_recorded < 1 {
        return Err(bad("flux_positions", o.flux_positions, "at least 3 positions and 1 recorded period"));
    }
    for (f, v) in [
        ("voltage_noise_v", o.voltage_noise_v),
        ("current_noise_a", o.current_noise_a),
        ("torque_noise", o.torque_noise.0),
        ("torque_noise_rel", o.torque_noise.1),
    ] {
        if !(v.is_finite() && v >= 0.0) {
            return Err(bad(f, v, "a non-negative finite noise level"));
        }
    }
    if !o.current_offset_a.is_finite() {
        return Err(bad("current_offset_a", o.current_offset_a, "a finite current in A"));
    }
    if let Some(c) = o.currents_a.iter().find(|c| !c.is_finite()) {
        return Err(bad("currents_a", c, "finite currents in A"));
    }
    for (f, n) in [("flux_positions", o.flux_positions), ("torque_positions", o.torque_positions)] {
        if n > MAX_POSITIONS {
            return Err(bad(f, n, &format!("at most {MAX_POSITIONS} blocked positions")));
        }
    }
    if o.currents_a.len() > 1000 {
        return Err(bad("currents_a", o.currents_a.len(), "at most 1000 DC currents"));
    }
    let per = o.sample_rate_hz / o.frequency_hz;
    if !(8.0..=1e7).contains(&per) {
        return Err(bad(
            "frequency_hz",
            o.frequency_hz,
            &format!(
                "a frequency with 8 to 10 million samples per period at {} Hz sampling ({} to {} Hz)",
                o.sample_rate_hz,
                o.sample_rate_hz / 1e7,
                o.sample_rate_hz / 8.0
            ),
        ));
    }
    let total = o.flux_positions as f64 * (o.settle_periods + o.periods_recorded) as f64 * per;
    if total > MAX_SAMPLES as f64 {
        return Err(bad(
            "flux experiment",
            format!("{total:.3e} samples"),
            &format!("at most {MAX_SAMPLES} samples (positions x periods x samples per period)"),
        ));
    }
    let mut noise = crate::math::GaussianNoise::new(o.seed);
    let w = 2.0 * std::f64::consts::PI * o.frequency_hz;
    let dt = 1.0 / o.sample_rate_hz;
    let per_period = (o.sample_rate_hz / o.frequency_hz).round() as usize;
    let mut flux = Vec::new();
    for p in 0..o.flux_positions {
        progress(p as f64 / o.flux_positions as f64);
        let x = period * p as f64 / o.flux_positions as f64;
        let sub = 8;
        let h = dt / sub as f64;
        // The periodic steady state under amplitude `amp`: its initial flux and its peak |current|.
        let steady = |amp: f64| -> (f64, f64) {
            let f = |phi: f64, t: f64| amp * (w * t).sin() - resistance_ohm * model.current(x, phi);
            let rk = |phi: &mut f64, t: &mut f64| rk4_step(&f, phi, t, h);
            let one_period = |phi0: f64| {
                let (mut phi, mut t, mut peak) = (phi0, 0.0, 0.0f64);
                for _ in 0..per_period * sub {
                    rk(&mut phi, &mut t);
                    peak = peak.max(model.current(x, phi).abs());
                }
                (phi, peak)
            };
            // The secant method on phi(T) - phi(0).
            let (mut a, mut b) = (-amp / w, -0.9 * amp / w);
            let (mut ga, mut gb) = (one_period(a).0 - a, one_period(b).0 - b);
            for _ in 0..30 {
                if (gb - ga).abs() < 1e-300 || gb.abs() < 1e-14 {
                    break;
                }
                let c = b - gb * (b - a) / (gb - ga);
                a = b;
                ga = gb;
                b = c;
                gb = one_period(b).0 - b;
            }
            (b, one_period(b).1)
        };
        let amplitude = match o.peak_current_a {
            None => o.voltage_amplitude_v,
            Some(ip) => {
                // A bench operator turns the amplitude up until the current peaks at `ip`. The peak
                // grows monotonically but steeply in saturation, so: bracket in log(amplitude), then
                // secant steps on log(peak / ip) safeguarded by bisection. The start is the chord
                // inductance at `ip`.
                let l = model.flux_at_current(x, ip) / ip;
                let amp0 = ip * (resistance_ohm * resistance_ohm + (w * l) * (w * l)).sqrt();
                let g = |ln_amp: f64| -> Result<f64> {
                    let peak = steady(ln_amp.exp()).1;
                    if peak.is_finite() && peak > 0.0 {
                        Ok((peak / ip).ln())
                    } else {
                        Err(bad("peak_current_a", ip, "a peak current the motor reaches"))
                    }
                };
                let unreachable = || bad("peak_current_a", ip, "a peak current the motor reaches");
                let (mut lo, mut glo) = (amp0.ln(), g(amp0.ln())?);
                let (mut hi, mut ghi) = (lo, glo);
                // Bracket the root: `glo <= 0 < ghi`, doubling or halving the amplitude.
                if glo > 0.0 {
                    while glo > 0.0 {
                        lo -= core::f64::consts::LN_2;
                        glo = g(lo)?;
                        if lo < hi - 60.0 {
                            return Err(unreachable());
                        }
                    }
                } else {
                    while ghi <= 0.0 {
                        hi += core::f64::consts::LN_2;
                        ghi = g(hi)?;
                        if hi > lo + 60.0 {
                            return Err(unreachable());
                        }
                    }
                }
                let mut best = if glo.abs() < ghi.abs() { lo } else { hi };
                for _ in 0..60 {
                    if hi - lo < 1e-7 || glo.abs().min(ghi.abs()) < 1e-6 {
                        break;
                    }
                    let secant = lo - glo * (hi - lo) / (ghi - glo);
                    let mid = 0.5 * (lo + hi);
                    let m = if secant > lo + 0.05 * (hi - lo) && secant < hi - 0.05 * (hi - lo) { secant } else { mid };
                    let gm = g(m)?;
                    if gm > 0.0 {
                        hi = m;
                        ghi = gm;
                    } else {
                        lo = m;
                        glo = gm;
                    }
                    best = if glo.abs() < ghi.abs() { lo } else { hi };
                }
                best.exp()
            }
        };
        let (b, _) = steady(amplitude);
        let f = |phi: f64, t: f64| amplitude * (w * t).sin() - resistance_ohm * model.current(x, phi);
        let rk = |phi: &mut f64, t: &mut f64| rk4_step(&f, phi, t, h);
        let mut phi = b;
        let mut t = 0.0;
        let total = (o.settle_periods + o.periods_recorded) * per_period;
        for n in 0..total {
            if n >= o.settle_periods * per_period {
                let tr = (n - o.settle_periods * per_period) as f64 * dt;
                flux.push(FluxRow {
                    position: x,
                    time_s: tr,
                    voltage_v: amplitude * (w * t).sin() + o.voltage_noise_v * noise.gauss(),
                    current_a: model.current(x, phi) + o.current_offset_a + o.current_noise_a * noise.gauss(),
                });
            }
            for _ in 0..sub {
                rk(&mut phi, &mut t);
            }
        }
    }
    let mut torque = Vec::new();
    for p in 0..o.torque_positions {
        let x = period * p as f64 / o.torque_positions as f64;
        for &i in &o.currents_a {
            let t = model.torque(x, model.flux_at_current(x, i));
            torque.push(TorqueRow {
                position: x,
                current_a: i,
                torque: t + (o.torque_noise.0 + o.torque_noise.1 * t.abs()) * noise.gauss(),
            });
        }
    }
    Ok((flux, torque))
}
