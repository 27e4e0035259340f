//! Parameters of a [`RunningDrive`] that may change between controller periods: the inverter's bus
//! voltage and the load (its torque, its extra inertia). Each takes effect at the next period, as a
//! new torque command does ([`RunningDrive::set_torque_command`]); the FMU's tunable parameters
//! (`docs/fmu.md`) are these setters.
//!
//! A bad value is refused with a parameter error naming the drive file's field, its value and what
//! is allowed, and the drive is left as it was.

use core::borrow::BorrowMut;

use vr_core::MagneticModel;

use super::sim::{Drive, Load, LoadTorque};
use super::RunningDrive;
use crate::{ControlError, Result};

impl<M: MagneticModel, D: BorrowMut<Drive<M>>> RunningDrive<M, D> {
    /// The inverter's bus voltage (V) from the next period on: the inner loop's commands are
    /// clamped to it and its PWM pulses switch it (paper Fig. 2). The flux profiles stay those the
    /// feedforward was designed for; a bus below what they need saturates (the summary warns).
    pub fn set_bus_voltage(&mut self, bus_voltage_v: f64) -> Result<()> {
        if !(bus_voltage_v.is_finite() && bus_voltage_v > 0.0) {
            return Err(ControlError::out_of_range(
                "inverter.bus_voltage_v",
                bus_voltage_v,
                "a positive finite voltage",
            ));
        }
        self.drive.borrow_mut().inverter.bus_voltage_v = bus_voltage_v;
        Ok(())
    }

    /// The load torque of a free load ([`Load::Inertia`]) from the next period on, its extra
    /// inertia kept. On a held speed ([`Load::ConstantSpeed`]) there is no load torque: an error
    /// naming `load` (change the held speed with [`RunningDrive::set_speed`]).
    pub fn set_load_torque(&mut self, torque: LoadTorque) -> Result<()> {
        match self.drive().load {
            Load::Inertia { extra_inertia, .. } => self.set_load(Load::Inertia { extra_inertia, torque }),
            Load::ConstantSpeed { .. } => Err(ControlError::out_of_range(
                "load",
                "ConstantSpeed",
                "an Inertia load for a load torque (a held speed takes no load torque)",
            )),
        }
    }

    /// The extra inertia (kg·m² or kg) of a free load from the next period on, its load torque
    /// kept; the rotor goes on at its present speed. On a held speed: an error naming `load`.
    pub fn set_extra_inertia(&mut self, extra_inertia: f64) -> Result<()> {
        match self.drive().load {
            Load::Inertia { torque, .. } => self.set_load(Load::Inertia { extra_inertia, torque }),
            Load::ConstantSpeed { .. } => Err(ControlError::out_of_range(
                "load",
                "ConstantSpeed",
                "an Inertia load for an extra inertia (a held speed has none)",
            )),
        }
    }
}

#[cfg(test)]
mod tests {
    use alloc::boxed::Box;
    use alloc::format;
    use alloc::vec::Vec;

    use crate::design::{design, ClassicShape, DesignPoint, Strategy};
    use crate::drive::{DeadbeatFlux, Drive, DriveBuilder, FluxObserver, Load, LoadTorque, TorqueCommand};
    use crate::{ProfileTable, TableFeedforward};
    use vr_core::SeparableModel;

    fn drive(load: Load) -> Drive<SeparableModel> {
        let motor = vr_rs1410::rs1410();
        let point = DesignPoint { torque: 170.0, speed: 3.0, samples: 360, bus_voltage_v: None };
        let table = ProfileTable::new(design(&motor, Strategy::Classic(ClassicShape::Cubic), &point).unwrap()).unwrap();
        DriveBuilder::new(motor)
            .feedforward(Box::new(TableFeedforward::new("cubic", table)))
            .inner_loop(Box::new(DeadbeatFlux::new(25_000.0, FluxObserver::Model)))
            .load(load)
            .torque_command(TorqueCommand::Constant(150.0))
            .duration_s(0.02)
            .build()
            .unwrap()
    }

    fn max_abs(v: &[f64]) -> f64 {
        v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
    }

    /// A bus step between two periods: up to it the run is the unstepped one; in the very next
    /// period the inverter applies at most the new bus, and the saturated phases exactly it
    /// (checked in the plant: each phase's flux moves by the applied volt-seconds less `r ∫ i dt`,
    /// the trapezoid over the period's ends); the energy audit still closes.
    #[test]
    fn a_bus_step_saturates_the_next_period_and_energy_balances() {
        let (mut a, mut b) = (drive(Load::ConstantSpeed { speed: 3.0 }), drive(Load::ConstantSpeed { speed: 3.0 }));
        let (mut ra, mut rb) = (a.start(None).unwrap(), b.start(None).unwrap());
        let mut vmax: f64 = 0.0;
        for _ in 0..200 {
            ra.step_period().unwrap();
            rb.step_period().unwrap();
            vmax = vmax.max(max_abs(ra.state().voltage_v));
        }
        assert_eq!(ra.state(), rb.state(), "two runs of one drive agree");
        assert!(vmax > 1.0, "the loop applies a voltage: {vmax}");
        let low = 0.25 * vmax;
        let r = rb.drive().plant.resistance_ohm();
        let period = rb.period_s();
        let flux0: Vec<f64> = rb.state().flux_wb.to_vec();
        let cur0: Vec<f64> = rb.state().current_a.to_vec();
        rb.set_bus_voltage(low).unwrap();
        rb.restart_statistics();
        ra.step_period().unwrap();
        rb.step_period().unwrap();
        let (va, vb) = (ra.state().voltage_v.to_vec(), rb.state().voltage_v.to_vec());
        assert!(max_abs(&va) > low * 1.01, "without the step the loop applies more than {low} V: {va:?}");
        assert!(max_abs(&vb) <= low * (1.0 + 1e-12), "the period after the step stays within {low} V: {vb:?}");
        let saturated = vb.iter().filter(|v| (v.abs() - low).abs() <= 1e-9 * low).count();
        assert!(saturated >= 1, "a phase runs at the new bus {low} V: {vb:?}");
        let s = rb.state();
        for j in 0..vb.len() {
            let volt_s = vb[j] * period - r * period * 0.5 * (cur0[j] + s.current_a[j]);
            let d_flux = s.flux_wb[j] - flux0[j];
            assert!(
                (d_flux - volt_s).abs() <= 0.02 * (low * period) + 1e-12,
                "phase {j}: flux moved {d_flux} Wb, the volt-seconds say {volt_s}"
            );
        }
        for _ in 0..300 {
            rb.step_period().unwrap();
            assert!(max_abs(rb.state().voltage_v) <= low * (1.0 + 1e-12));
        }
        let sum = rb.summary();
        assert!(sum.energy_residual_percent < 1e-3, "energy balance after the bus step: {sum:?}");
        assert!(sum.warnings.iter().any(|w| w.contains("bus saturated")), "{:?}", sum.warnings);
        // Back to the original bus: the loop applies more than `low` again.
        rb.set_bus_voltage(300.0).unwrap();
        let mut after: f64 = 0.0;
        for _ in 0..50 {
            rb.step_period().unwrap();
            after = after.max(max_abs(rb.state().voltage_v));
        }
        assert!(after > low * 1.01, "{after}");
    }

    /// Bad bus voltages are refused naming the field; the drive keeps its bus.
    #[test]
    fn a_bad_bus_voltage_is_refused_naming_the_field() {
        let mut d = drive(Load::ConstantSpeed { speed: 3.0 });
        let mut run = d.start(None).unwrap();
        for v in [f64::NAN, f64::INFINITY, 0.0, -300.0] {
            let e = run.set_bus_voltage(v).unwrap_err();
            let m = format!("{e}");
            assert!(m.contains("inverter.bus_voltage_v") && m.contains("positive"), "{m}");
            assert_eq!(run.drive().inverter.bus_voltage_v, 300.0);
        }
        run.step_period().unwrap();
    }

    /// A load-torque step on a free load: the same period's speed change follows `J dw/dt = T - T_L`
    /// (the torque and the speed at the period's ends, a trapezoid), with the new load from the next
    /// period on; a held speed refuses a load torque, naming `load`; a negative inertia is refused.
    #[test]
    fn a_load_torque_step_decelerates_by_newtons_law() {
        let extra = 0.05;
        let mut d = drive(Load::Inertia { extra_inertia: extra, torque: LoadTorque::Constant(150.0) });
        let j_total = d.plant.mechanics().inertia + extra;
        let damping = d.plant.mechanics().damping;
        let mut run = d.start(None).unwrap();
        for _ in 0..100 {
            run.step_period().unwrap();
        }
        let load = 1500.0;
        run.set_load_torque(LoadTorque::Constant(load)).unwrap();
        let period = run.period_s();
        let (w0, t0) = (run.state().speed, run.state().torque);
        run.step_period().unwrap();
        let (w1, t1) = (run.state().speed, run.state().torque);
        let expected = period * (0.5 * (t0 + t1) - load - damping * 0.5 * (w0 + w1)) / j_total;
        assert!(
            ((w1 - w0) - expected).abs() <= 0.02 * expected.abs(),
            "speed change {} rad/s, Newton's law {expected}",
            w1 - w0
        );
        assert!(w1 < w0, "a load 10 times the torque decelerates: {w0} -> {w1}");
        let e = run.set_extra_inertia(-1.0).unwrap_err();
        assert!(format!("{e}").contains("load.Inertia.extra_inertia"), "{e}");
        run.set_extra_inertia(2.0 * extra).unwrap();
        run.step_period().unwrap();

        let mut held = drive(Load::ConstantSpeed { speed: 3.0 });
        let mut run = held.start(None).unwrap();
        let e = run.set_load_torque(LoadTorque::Constant(1.0)).unwrap_err();
        assert!(format!("{e}").contains("load"), "{e}");
        assert!(run.set_extra_inertia(1.0).is_err());
        assert!(matches!(run.drive().load, Load::ConstantSpeed { speed } if speed == 3.0));
    }
}
