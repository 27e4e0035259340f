//! Designed profiles cached by the hash of their inputs, so that sweeps, maps and repeated runs design
//! each profile once: [`design_cached`] is [`design`] behind a process-wide cache.
//!
//! The key is a 128-bit FNV-1a hash of the inputs written out in full (`{:?}` of the motor, the
//! strategy, the design point and the default design options; `{:?}` of an `f64` is its exact
//! shortest form), with the crate version. Concurrent callers of the same key wait for the first one's
//! design instead of designing it again. A [`ProfileStore`] set by [`set_profile_store`] backs the
//! cache (the facade's `vr_drive::cache::DiskStore` keeps profiles on disk across runs: it is keyed by
//! the inputs, not by the design code, so clear it after changing that code).

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock, RwLock};

use alloc::boxed::Box;
use alloc::format;
use alloc::string::String;
use core::fmt::Debug;
use core::sync::atomic::{AtomicUsize, Ordering};

use vr_core::{MagneticModel, Motor};

use crate::design::{design, DesignPoint, SlpOptions, Strategy};
use crate::profile::SampledProfile;
use crate::{ControlError, Result};

/// A place the cache keeps profiles beyond the process (a directory, say).
pub trait ProfileStore: Send + Sync {
    /// The profile stored under `key` (a 32-digit hex hash), if any.
    fn load(&self, key: &str) -> Option<SampledProfile>;
    /// Store `profile` under `key` (failures are the store's to ignore: the cache works without it).
    fn save(&self, key: &str, profile: &SampledProfile);
    /// The design error stored under `key`, if any. Only [`ControlError::BusTooLow`] is kept (see
    /// [`ProfileStore::save_error`]); none by default.
    fn load_error(&self, key: &str) -> Option<ControlError> {
        let _ = key;
        None
    }
    /// Store the error a design of `key` ended in. The cache passes only
    /// [`ControlError::BusTooLow`]: it is found after a whole design (every candidate tried), where
    /// the other errors are found at once. Ignored by default.
    fn save_error(&self, key: &str, error: &ControlError) {
        let _ = (key, error);
    }
}

/// Most profiles kept in memory (each a few kB); beyond it new designs are not kept.
pub const MAX_CACHED_PROFILES: usize = 4096;

type Slot = Arc<OnceLock<Result<SampledProfile>>>;

fn memory() -> &'static Mutex<HashMap<u128, Slot>> {
    static MEMORY: OnceLock<Mutex<HashMap<u128, Slot>>> = OnceLock::new();
    MEMORY.get_or_init(|| Mutex::new(HashMap::new()))
}

fn store() -> &'static RwLock<Option<Box<dyn ProfileStore>>> {
    static STORE: RwLock<Option<Box<dyn ProfileStore>>> = RwLock::new(None);
    &STORE
}

static DESIGNS: AtomicUsize = AtomicUsize::new(0);
static HITS: AtomicUsize = AtomicUsize::new(0);

/// Back the cache with `s` (or with nothing).
pub fn set_profile_store(s: Option<Box<dyn ProfileStore>>) {
    if let Ok(mut g) = store().write() {
        *g = s;
    }
}

/// `(designs made, designs served from the cache or its store)` since the start of the process.
pub fn profile_cache_counts() -> (usize, usize) {
    (DESIGNS.load(Ordering::Relaxed), HITS.load(Ordering::Relaxed))
}

/// Forget every profile kept in memory (the store keeps its own).
pub fn clear_profile_cache() {
    if let Ok(mut m) = memory().lock() {
        m.clear();
    }
}

/// FNV-1a, 128 bits, fed as a `fmt::Write` (text) or with numbers' bits.
struct Fnv(u128);

impl Fnv {
    const OFFSET: u128 = 0x6c62_272e_07bb_0142_62b8_2175_6295_c58d;
    const PRIME: u128 = 0x0000_0000_0100_0000_0000_0000_0000_013b;
    fn bytes(&mut self, b: &[u8]) {
        for x in b {
            self.0 = (self.0 ^ u128::from(*x)).wrapping_mul(Self::PRIME);
        }
    }
    fn f64(&mut self, v: f64) {
        self.bytes(&v.to_bits().to_le_bytes());
    }
}

impl core::fmt::Write for Fnv {
    fn write_str(&mut self, s: &str) -> core::fmt::Result {
        self.bytes(s.as_bytes());
        Ok(())
    }
}

/// The key of a design: the hash of its inputs written out in full (`{:?}`), a flux map's table by
/// the bits of its nodes (what its model is built from: writing out its cells is slow).
pub fn profile_key<M: MagneticModel + Debug>(motor: &Motor<M>, strategy: Strategy, point: &DesignPoint) -> u128 {
    use core::fmt::Write as _;
    let mut h = Fnv(Fnv::OFFSET);
    let _ = write!(
        h,
        "vr-control {} | {strategy:?} | {point:?} | {:?} | ",
        env!("CARGO_PKG_VERSION"),
        SlpOptions::default()
    );
    match motor.magnetics().as_tabulated() {
        Some(t) => {
            let _ = write!(
                h,
                "{:?} {:?} {:?} {:?} {:?} tabulated ",
                motor.name(),
                motor.geometry(),
                motor.resistance_ohm(),
                motor.flux_limit_wb(),
                motor.mechanics()
            );
            let (nx, ni) = t.grid_size();
            h.bytes(&(nx as u64).to_le_bytes());
            h.bytes(&(ni as u64).to_le_bytes());
            t.table_currents().iter().for_each(|c| h.f64(*c));
            for a in 0..nx {
                h.f64(t.node_position(a));
                (0..ni).for_each(|b| h.f64(t.node_flux(a, b)));
            }
        }
        None => {
            let _ = write!(h, "{motor:?}");
        }
    }
    h.0
}

/// [`design`], each set of inputs designed once per process (and once per store).
pub fn design_cached<M: MagneticModel + Debug>(
    motor: &Motor<M>,
    strategy: Strategy,
    point: &DesignPoint,
) -> Result<SampledProfile> {
    design_cached_by(motor, strategy, point, || design(motor, strategy, point))
}

/// [`design_cached`] with the design made by `make` when it is not in the cache: `make` must give
/// exactly what `design(motor, strategy, point)` gives (a [`crate::design::ScheduledDesigner`] of
/// the point's torque, say, which shares the speed-free work of a row of speeds). The key is the
/// same, so either fills the cache for the other.
pub fn design_cached_by<M: MagneticModel + Debug>(
    motor: &Motor<M>,
    strategy: Strategy,
    point: &DesignPoint,
    make: impl FnOnce() -> Result<SampledProfile>,
) -> Result<SampledProfile> {
    let key = profile_key(motor, strategy, point);
    let hex: String = format!("{key:032x}");
    let slot = match memory().lock() {
        Ok(mut m) => {
            if let Some(s) = m.get(&key) {
                Some(s.clone())
            } else if m.len() < MAX_CACHED_PROFILES {
                let s: Slot = Arc::new(OnceLock::new());
                m.insert(key, s.clone());
                Some(s)
            } else {
                None
            }
        }
        Err(_) => None,
    };
    let run = || -> Result<SampledProfile> {
        if let Ok(g) = store().read() {
            if let Some(s) = g.as_ref() {
                if let Some(p) = s.load(&hex) {
                    HITS.fetch_add(1, Ordering::Relaxed);
                    return Ok(p);
                }
                if let Some(e) = s.load_error(&hex) {
                    HITS.fetch_add(1, Ordering::Relaxed);
                    return Err(e);
                }
            }
        }
        DESIGNS.fetch_add(1, Ordering::Relaxed);
        let made = make();
        if let Some(s) = store().read().ok().as_ref().and_then(|g| g.as_ref()) {
            match &made {
                Ok(p) => s.save(&hex, p),
                Err(e @ ControlError::BusTooLow { .. }) => s.save_error(&hex, e),
                Err(_) => {}
            }
        }
        made
    };
    match slot {
        Some(slot) => {
            let mut made = false;
            let r = slot.get_or_init(|| {
                made = true;
                run()
            });
            if !made && r.is_ok() {
                HITS.fetch_add(1, Ordering::Relaxed);
            }
            r.clone()
        }
        None => run(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_design_is_made_once_and_served_equal() {
        let motor = vr_core::Motor::new(vr_core::MotorParams {
            name: "cache test".into(),
            geometry: vr_core::Geometry::rotating(150, 3).unwrap(),
            magnetics: vr_core::SeparableModel::new(vec![9.0, 0.0, 3.0, 0.0, 10.0], 0.0, vec![-6.0, 0.9, -0.2], 150.0)
                .unwrap(),
            resistance_ohm: 1.5,
            flux_limit_wb: 0.85,
            mechanics: vr_core::Mechanics { inertia: 0.05, damping: 0.02 },
        })
        .unwrap();
        let point = DesignPoint { torque: 77.0, speed: 0.0, samples: 120, bus_voltage_v: None };
        let a = design_cached(&motor, Strategy::MinCopper, &point).unwrap();
        // Kept: the slot of its key holds the design.
        let key = profile_key(&motor, Strategy::MinCopper, &point);
        let kept = memory().lock().unwrap().get(&key).and_then(|s| s.get().cloned());
        assert_eq!(kept, Some(Ok(a.clone())));
        let b = design_cached(&motor, Strategy::MinCopper, &point).unwrap();
        assert_eq!(a, b);
        assert_eq!(a, design(&motor, Strategy::MinCopper, &point).unwrap());
        // A different input is a different key.
        let other = DesignPoint { torque: 77.000000001, ..point };
        assert_ne!(profile_key(&motor, Strategy::MinCopper, &point), profile_key(&motor, Strategy::MinCopper, &other));
        assert_ne!(design_cached(&motor, Strategy::MinCopper, &other).unwrap(), a);
    }
}
