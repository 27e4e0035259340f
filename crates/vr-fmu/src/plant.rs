//! The plant alone: a motor's flux-state equations (paper eq. (1)-(3): `dPhi_j/dt = v_j - r i_j`,
//! `i_j = i(x_j, Phi_j)`, `J dw/dt = T - T_load - D w`, `dx/dt = w`) under the phase voltages the host
//! applies, held over a communication step and integrated by classical RK4 in equal substeps no
//! longer than `max_step`.

use vr_drive::core::{Magnetics, Motor};

pub struct Plant {
    motor: Motor<Magnetics>,
    /// Fluxes, then speed, then position.
    y: Vec<f64>,
    current: Vec<f64>,
    torque: f64,
    // RK4 scratch.
    k: [Vec<f64>; 4],
    tmp: Vec<f64>,
    cur: Vec<f64>,
}

impl Plant {
    pub fn new(motor: Motor<Magnetics>, x0: f64, w0: f64) -> Self {
        let p = motor.n_phases();
        let mut y = vec![0.0; p + 2];
        y[p] = w0;
        y[p + 1] = x0;
        let z = vec![0.0; p + 2];
        let mut s = Plant {
            motor,
            y,
            current: vec![0.0; p],
            torque: 0.0,
            k: [z.clone(), z.clone(), z.clone(), z.clone()],
            tmp: z,
            cur: vec![0.0; p],
        };
        s.refresh();
        s
    }
    pub fn n_phases(&self) -> usize {
        self.motor.n_phases()
    }
    pub fn flux(&self) -> &[f64] {
        &self.y[..self.n_phases()]
    }
    pub fn current(&self) -> &[f64] {
        &self.current
    }
    pub fn torque(&self) -> f64 {
        self.torque
    }
    pub fn speed(&self) -> f64 {
        self.y[self.n_phases()]
    }
    pub fn position(&self) -> f64 {
        self.y[self.n_phases() + 1]
    }
    pub fn magnetic_energy(&self) -> f64 {
        self.motor.magnetic_energy(self.position(), self.flux())
    }
    fn refresh(&mut self) {
        let p = self.n_phases();
        self.torque = self.motor.currents_and_torque(self.y[p + 1], &self.y[..p], &mut self.current);
    }

    /// `dy/dt` at `y` (a held speed: `dw/dt = 0`).
    fn rhs(motor: &Motor<Magnetics>, v: &[f64], load: f64, held: bool, y: &[f64], cur: &mut [f64], dy: &mut [f64]) {
        let p = v.len();
        let t = motor.currents_and_torque(y[p + 1], &y[..p], cur);
        let r = motor.resistance_ohm();
        for j in 0..p {
            dy[j] = v[j] - r * cur[j];
        }
        let m = motor.mechanics();
        dy[p] = if held { 0.0 } else { (t - load - m.damping * y[p]) / m.inertia };
        dy[p + 1] = y[p];
    }

    pub fn advance(&mut self, v: &[f64], load: f64, speed: Option<f64>, dt: f64, max_step: f64) -> Result<(), String> {
        let p = self.n_phases();
        if let Some(w) = speed {
            self.y[p] = w;
        }
        if dt > 0.0 {
            let n = (dt / max_step - 1e-9).ceil().max(1.0);
            if n > 1e9 {
                return Err(format!("a step of {dt} s in substeps of at most {max_step} s: more than 1e9 substeps"));
            }
            let h = dt / n;
            let held = speed.is_some();
            for _ in 0..n as usize {
                let [k1, k2, k3, k4] = &mut self.k;
                Self::rhs(&self.motor, v, load, held, &self.y, &mut self.cur, k1);
                axpy(&mut self.tmp, &self.y, 0.5 * h, k1);
                Self::rhs(&self.motor, v, load, held, &self.tmp, &mut self.cur, k2);
                axpy(&mut self.tmp, &self.y, 0.5 * h, k2);
                Self::rhs(&self.motor, v, load, held, &self.tmp, &mut self.cur, k3);
                axpy(&mut self.tmp, &self.y, h, k3);
                Self::rhs(&self.motor, v, load, held, &self.tmp, &mut self.cur, k4);
                for i in 0..p + 2 {
                    self.y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
                }
            }
            if !self.y.iter().all(|v| v.is_finite()) {
                return Err("the state is no longer finite (a voltage far beyond the motor's range?)".into());
            }
        }
        self.refresh();
        Ok(())
    }
}

/// `out = y + a k`.
fn axpy(out: &mut [f64], y: &[f64], a: f64, k: &[f64]) {
    for ((o, y), k) in out.iter_mut().zip(y).zip(k) {
        *o = y + a * k;
    }
}
