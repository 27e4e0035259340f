//! The motor file of the contract (RON), its serde types, and their validation into a [`Motor`].
//!
//! Serde types are a compatibility boundary, kept apart from the runtime types; every field is
//! checked once, in [`MotorFile::into_motor`].
//!
//! ```
//! let text = r#"Motor(
//!     name: "demo",
//!     geometry: Rotating(teeth: 150, phases: 3),
//!     resistance_ohm: 1.5,
//!     magnetics: Separable(
//!         iron: Polynomial([9.0, 0.0, 3.0, 0.0, 10.0]),
//!         airgap: Fourier(r0: 0.0, cos: [-6.0, 0.9, -0.2]),
//!     ),
//!     flux_limit_wb: 0.85,
//!     mechanics: Rotor(inertia_kg_m2: 0.05, damping_nm_s_per_rad: 0.02),
//! )"#;
//! let motor = vr_core::file::parse_motor(text).unwrap();
//! assert_eq!(motor.n_phases(), 3);
//! ```

use serde::{Deserialize, Serialize};

use crate::geometry::{Geometry, MotionKind, PhaseGeometry};
use crate::magnetics::{MagneticModel, PhaseLayout};
use crate::motor::{Mechanics, Motor, MotorParams};
use crate::separable::{SeparableModel, TorqueCoefficient};
use crate::tabulated::{Alignment, TableData, TabulatedModel};
use crate::{CoreError, Result};

/// `Motor(...)`: the whole file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename = "Motor", deny_unknown_fields)]
pub struct MotorFile {
    /// Label.
    pub name: String,
    /// `Rotating(teeth, phases)` or `Linear(pitch_m, phases)`.
    pub geometry: GeometryFile,
    /// Winding resistance (Ω).
    pub resistance_ohm: f64,
    /// The magnetic model.
    pub magnetics: MagneticsFile,
    /// Flux limit (Wb).
    pub flux_limit_wb: f64,
    /// The largest current (A) a design or a drive may use: `6.0` (or `Some(6.0)`); for a flux map the
    /// default is the table's largest current.
    #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "bare_or_some")]
    pub current_limit_a: Option<f64>,
    /// `Rotor(...)` or `Mover(...)`.
    pub mechanics: MechanicsFile,
    /// Optional Steinmetz-type iron loss of each phase, `Some(IronLoss(hysteresis_j_per_wb_beta: ..,
    /// beta: .., eddy_w_per_v2: ..))` ([`crate::motor::IronLoss`] gives its definition); without it
    /// no iron loss is counted.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub iron_loss: Option<crate::motor::IronLoss>,
}

/// Geometry as written in a file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum GeometryFile {
    /// Rotating: rotor teeth and phases.
    Rotating {
        /// Rotor teeth M.
        teeth: u32,
        /// Phases.
        phases: u32,
    },
    /// Linear: tooth pitch and phases.
    Linear {
        /// Tooth pitch (m).
        pitch_m: f64,
        /// Phases.
        phases: u32,
    },
}

/// The magnetic model as written in a file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum MagneticsFile {
    /// The paper's separable model (5).
    Separable {
        /// `F(Phi)`.
        iron: IronFile,
        /// `R(x)`.
        airgap: AirgapFile,
    },
    /// A flux map (FEA or measured): CSV, long format, columns found by name with units in the name
    /// (docs/CONTRACT.md, "Flux-map motors"); the path is relative to the motor file.
    Tabulated {
        /// The CSV file.
        file: String,
        /// Where full alignment is, in the table's own position unit: a number (default 0) or `Auto`
        /// (half a period from the smallest small-current inductance).
        #[serde(default, skip_serializing_if = "AlignedAt::is_zero")]
        aligned_at: AlignedAt,
        /// The tool's own torque table (same conventions, a `torque` column), for a cross-check only.
        #[serde(default, skip_serializing_if = "Option::is_none", deserialize_with = "bare_or_some")]
        torque_file: Option<String>,
    },
}

/// `aligned_at`: a position in the table's unit, or `Auto`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(untagged)]
pub enum AlignedAt {
    /// Full alignment at this position (table units).
    At(f64),
    /// Found from the table.
    #[serde(serialize_with = "auto_word")]
    Auto,
}

impl Default for AlignedAt {
    fn default() -> Self {
        AlignedAt::At(0.0)
    }
}

impl AlignedAt {
    fn is_zero(&self) -> bool {
        *self == AlignedAt::At(0.0)
    }
}

fn auto_word<S: serde::Serializer>(s: S) -> core::result::Result<S::Ok, S::Error> {
    s.serialize_unit_variant("AlignedAt", 1, "Auto")
}

impl<'de> Deserialize<'de> for AlignedAt {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> core::result::Result<Self, D::Error> {
        struct V;
        impl<'de> serde::de::Visitor<'de> for V {
            type Value = AlignedAt;
            fn expecting(&self, f: &mut core::fmt::Formatter) -> core::fmt::Result {
                f.write_str("a position (a number in the table's unit) or Auto")
            }
            fn visit_f64<E: serde::de::Error>(self, v: f64) -> core::result::Result<AlignedAt, E> {
                Ok(AlignedAt::At(v))
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> core::result::Result<AlignedAt, E> {
                Ok(AlignedAt::At(v as f64))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> core::result::Result<AlignedAt, E> {
                Ok(AlignedAt::At(v as f64))
            }
            // RON hands a bare identifier (`Auto`) to `deserialize_any` as a unit value.
            fn visit_unit<E: serde::de::Error>(self) -> core::result::Result<AlignedAt, E> {
                Ok(AlignedAt::Auto)
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> core::result::Result<AlignedAt, E> {
                if v == "Auto" {
                    Ok(AlignedAt::Auto)
                } else {
                    Err(E::custom(format!("aligned_at: expected a number or Auto, found {v}")))
                }
            }
            fn visit_enum<A: serde::de::EnumAccess<'de>>(self, a: A) -> core::result::Result<AlignedAt, A::Error> {
                use serde::de::VariantAccess;
                let (name, rest): (String, _) = a.variant()?;
                rest.unit_variant()?;
                self.visit_str(&name)
            }
        }
        d.deserialize_any(V)
    }
}

/// Accept `6.0` as well as `Some(6.0)` (and `None`) for an optional field.
fn bare_or_some<'de, D, T>(d: D) -> core::result::Result<Option<T>, D::Error>
where
    D: serde::Deserializer<'de>,
    T: Deserialize<'de>,
{
    #[derive(Deserialize)]
    #[serde(untagged)]
    enum Either<T> {
        Some(Option<T>),
        Bare(T),
    }
    Ok(match Either::<T>::deserialize(d)? {
        Either::Some(v) => v,
        Either::Bare(v) => Some(v),
    })
}

/// Which table a loader is asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TableKind {
    /// Flux linkage (a column naming `flux` or `psi`, Wb).
    Flux,
    /// Torque (a column naming `torque`, N·m or N).
    Torque,
}

/// The iron part.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub enum IronFile {
    /// `[F_1, ..., F_H]`, eq. (12).
    Polynomial(Vec<f64>),
}

/// The air-gap part.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum AirgapFile {
    /// `R0` and `[R_1, ..., R_L]`, eq. (16).
    Fourier {
        /// `R0` (A/Wb).
        r0: f64,
        /// `[R_1, ..., R_L]` (A/Wb).
        cos: Vec<f64>,
    },
}

/// Mechanics as written in a file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum MechanicsFile {
    /// A rotor.
    Rotor {
        /// Inertia (kg·m²).
        inertia_kg_m2: f64,
        /// Damping (N·m·s/rad).
        damping_nm_s_per_rad: f64,
    },
    /// A linear mover.
    Mover {
        /// Mass (kg).
        mass_kg: f64,
        /// Damping (N·s/m).
        damping_n_s_per_m: f64,
    },
}

/// Every magnetic model a motor file can name: the runtime counterpart of [`MagneticsFile`].
#[derive(Debug, Clone, PartialEq)]
#[non_exhaustive]
pub enum Magnetics {
    /// The separable model.
    Separable(SeparableModel),
    /// A tabulated flux map.
    Tabulated(TabulatedModel),
    /// A model supplied by code (a type of one's own, e.g. a [`crate::FluxLinkageModel`]), so that a
    /// drive file can name it (`motor: Custom("name")`) and it goes wherever a shipped model goes.
    Custom(CustomMagnetics),
}

/// A magnetic model of one's own behind a shared pointer: one of [`Magnetics`], so that a drive,
/// the figures and the loaders take it like a shipped model. Made by [`CustomMagnetics::motor`] from a
/// validated `Motor<M>`; equal to another only when both share the same model.
#[derive(Clone)]
pub struct CustomMagnetics {
    name: String,
    period: f64,
    model: std::sync::Arc<dyn MagneticModel + Send + Sync>,
}

impl core::fmt::Debug for CustomMagnetics {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("CustomMagnetics").field("name", &self.name).field("period", &self.period).finish()
    }
}

impl PartialEq for CustomMagnetics {
    fn eq(&self, other: &Self) -> bool {
        std::sync::Arc::ptr_eq(&self.model, &other.model)
    }
}

impl CustomMagnetics {
    /// `motor` (validated by [`Motor::new`]) as a `Motor<Magnetics>`: the same name, geometry,
    /// resistance, flux and current limits, mechanics and warnings, its model behind an `Arc`. The
    /// checks of [`Motor::new`] run again (a few hundred model evaluations).
    ///
    /// ```
    /// use vr_core::{file::{CustomMagnetics, Magnetics}, Geometry, Mechanics, Motor, MotorParams, SeparableModel};
    /// let own = Motor::new(MotorParams {
    ///     name: "mine".into(),
    ///     geometry: Geometry::rotating(4, 3).unwrap(),
    ///     magnetics: SeparableModel::new(vec![6.0, 0.0, 1.0], 0.0, vec![-4.0], 4.0).unwrap(),
    ///     resistance_ohm: 0.8,
    ///     flux_limit_wb: 1.0,
    ///     mechanics: Mechanics { inertia: 0.002, damping: 0.001 },
    /// }).unwrap();
    /// let m = CustomMagnetics::motor(own.clone()).unwrap();
    /// assert!(matches!(m.magnetics(), Magnetics::Custom(c) if c.name() == "mine"));
    /// assert_eq!(m.torque(0.3, &[0.4, 0.1, 0.2]), own.torque(0.3, &[0.4, 0.1, 0.2]));
    /// ```
    pub fn motor<M: MagneticModel + Clone + Send + Sync + 'static>(motor: Motor<M>) -> Result<Motor<Magnetics>> {
        let limit = motor.explicit_current_limit_a();
        let warnings = motor.warnings().to_vec();
        let (name, geometry, r, flux_limit, mechanics) = (
            motor.name().to_string(),
            *motor.geometry(),
            motor.resistance_ohm(),
            motor.flux_limit_wb(),
            motor.mechanics(),
        );
        let custom = CustomMagnetics {
            name: name.clone(),
            period: geometry.period(),
            model: std::sync::Arc::new(motor.magnetics().clone()),
        };
        let m = Motor::new(MotorParams {
            name,
            geometry,
            magnetics: Magnetics::Custom(custom),
            resistance_ohm: r,
            flux_limit_wb: flux_limit,
            mechanics,
        })?
        .with_current_limit(limit)?;
        let known = m.warnings().to_vec();
        Ok(warnings.into_iter().filter(|w| !known.contains(w)).fold(m, |m, w| m.with_warning(w)))
    }
    /// The motor's name.
    pub fn name(&self) -> &str {
        &self.name
    }
    /// The model.
    pub fn model(&self) -> &(dyn MagneticModel + Send + Sync) {
        &*self.model
    }
}

impl Magnetics {
    /// The separable model, if that is what this is.
    pub fn as_separable(&self) -> Option<&SeparableModel> {
        match self {
            Magnetics::Separable(m) => Some(m),
            _ => None,
        }
    }
}

macro_rules! dispatch {
    ($self:ident, $m:ident => $e:expr) => {
        match $self {
            Magnetics::Separable($m) => $e,
            Magnetics::Tabulated($m) => $e,
            Magnetics::Custom(c) => {
                let $m = c.model();
                $e
            }
        }
    };
}

impl MagneticModel for Magnetics {
    fn current(&self, x: f64, phi: f64) -> f64 {
        dispatch!(self, m => m.current(x, phi))
    }
    fn dcurrent_dflux(&self, x: f64, phi: f64) -> f64 {
        dispatch!(self, m => m.dcurrent_dflux(x, phi))
    }
    fn torque(&self, x: f64, phi: f64) -> f64 {
        dispatch!(self, m => m.torque(x, phi))
    }
    fn energy(&self, x: f64, phi: f64) -> f64 {
        dispatch!(self, m => m.energy(x, phi))
    }
    fn coenergy(&self, x: f64, phi: f64) -> f64 {
        dispatch!(self, m => m.coenergy(x, phi))
    }
    fn flux_at_current(&self, x: f64, i: f64) -> f64 {
        dispatch!(self, m => m.flux_at_current(x, i))
    }
    fn currents_and_torque(&self, x: f64, layout: &PhaseLayout, flux: &[f64], current: &mut [f64]) -> f64 {
        dispatch!(self, m => m.currents_and_torque(x, layout, flux, current))
    }
    fn currents(&self, x: f64, layout: &PhaseLayout, flux: &[f64], current: &mut [f64]) {
        dispatch!(self, m => m.currents(x, layout, flux, current))
    }
    fn as_separable(&self) -> Option<&SeparableModel> {
        match self {
            Magnetics::Separable(m) => Some(m),
            // A custom model that is the paper's separable one keeps its fast paths.
            Magnetics::Custom(c) => c.model().as_separable(),
            Magnetics::Tabulated(_) => None,
        }
    }
    fn current_limit_a(&self) -> Option<f64> {
        dispatch!(self, m => m.current_limit_a())
    }
    fn as_tabulated(&self) -> Option<&TabulatedModel> {
        match self {
            Magnetics::Tabulated(m) => Some(m),
            Magnetics::Custom(c) => c.model().as_tabulated(),
            Magnetics::Separable(_) => None,
        }
    }
}

impl TorqueCoefficient for Magnetics {
    /// The separable model's `h(x)`; for a flux map and a custom model the small-flux limit
    /// `lim T / Phi² = -1/2 d(∂i/∂Phi at 0)/dx` (a central difference over 1e-5 of the period for a
    /// custom model), an approximation once the iron saturates.
    fn torque_coefficient(&self, x: f64) -> f64 {
        match self {
            Magnetics::Separable(m) => m.torque_coefficient(x),
            Magnetics::Tabulated(m) => m.torque_coefficient(x),
            Magnetics::Custom(c) => {
                let h = 1e-5 * c.period;
                -0.5 * (c.model().dcurrent_dflux(x + h, 0.0) - c.model().dcurrent_dflux(x - h, 0.0)) / (2.0 * h)
            }
        }
    }
}

impl MotorFile {
    /// Validate into a runtime motor; the error names the field, the value and what is allowed. A
    /// `Tabulated` model needs its table: use [`MotorFile::into_motor_with`].
    pub fn into_motor(self) -> Result<Motor<Magnetics>> {
        self.into_motor_with(|f, _| {
            Err(CoreError::Inconsistent {
                field: "magnetics.Tabulated.file".into(),
                reason: format!("{f}: this caller cannot read flux-map files"),
            })
        })
    }

    /// Validate into a runtime motor, `load` reading a table file named by the motor file (a flux
    /// map or its torque cross-check) into SI rows.
    pub fn into_motor_with(self, load: impl Fn(&str, TableKind) -> Result<TableData>) -> Result<Motor<Magnetics>> {
        let geometry = match self.geometry {
            GeometryFile::Rotating { teeth, phases } => Geometry::rotating(teeth, phases)?,
            GeometryFile::Linear { pitch_m, phases } => Geometry::linear(pitch_m, phases)?,
        };
        let k = geometry.spatial_frequency();
        let magnetics = match self.magnetics {
            MagneticsFile::Separable { iron: IronFile::Polynomial(f), airgap: AirgapFile::Fourier { r0, cos } } => {
                Magnetics::Separable(SeparableModel::new(f, r0, cos, k)?)
            }
            MagneticsFile::Tabulated { file, aligned_at, torque_file } => {
                let flux = load(&file, TableKind::Flux)?;
                let alignment = match aligned_at {
                    AlignedAt::At(p) if p.is_finite() => Alignment::At(p * flux.position_scale),
                    AlignedAt::At(p) => {
                        return Err(CoreError::out_of_range("magnetics.aligned_at", p, "a finite position or Auto"))
                    }
                    AlignedAt::Auto => Alignment::Auto,
                };
                let torque = match &torque_file {
                    Some(t) => Some(load(t, TableKind::Torque)?),
                    None => None,
                };
                Magnetics::Tabulated(TabulatedModel::from_table(&flux, geometry.period(), alignment, torque.as_ref())?)
            }
        };
        let mechanics = match (self.mechanics, geometry.kind()) {
            (MechanicsFile::Rotor { inertia_kg_m2, damping_nm_s_per_rad }, MotionKind::Rotating) => {
                Mechanics { inertia: inertia_kg_m2, damping: damping_nm_s_per_rad }
            }
            (MechanicsFile::Mover { mass_kg, damping_n_s_per_m }, MotionKind::Linear) => {
                Mechanics { inertia: mass_kg, damping: damping_n_s_per_m }
            }
            (MechanicsFile::Rotor { .. }, MotionKind::Linear) => {
                return Err(CoreError::Inconsistent {
                    field: "mechanics".into(),
                    reason: "a Linear geometry needs Mover(mass_kg, damping_n_s_per_m), not Rotor".into(),
                })
            }
            (MechanicsFile::Mover { .. }, MotionKind::Rotating) => {
                return Err(CoreError::Inconsistent {
                    field: "mechanics".into(),
                    reason: "a Rotating geometry needs Rotor(inertia_kg_m2, damping_nm_s_per_rad), not Mover".into(),
                })
            }
        };
        let notes: Vec<String> = match &magnetics {
            Magnetics::Tabulated(t) => t.warnings().to_vec(),
            _ => Vec::new(),
        };
        let motor = Motor::new(MotorParams {
            name: self.name,
            geometry,
            magnetics,
            resistance_ohm: self.resistance_ohm,
            flux_limit_wb: self.flux_limit_wb,
            mechanics,
        })?
        .with_current_limit(self.current_limit_a)?
        .with_iron_loss(self.iron_loss)?;
        Ok(notes.into_iter().fold(motor, |m, n| m.with_warning(n)))
    }

    /// The file of a separable motor, for writing out (e.g. after identification).
    pub fn from_separable(motor: &Motor<SeparableModel>) -> Self {
        let geometry = match *motor.geometry() {
            Geometry::Rotating { teeth, phases } => GeometryFile::Rotating { teeth, phases },
            Geometry::Linear { pitch_m, phases } => GeometryFile::Linear { pitch_m, phases },
        };
        let m = motor.magnetics();
        let mech = motor.mechanics();
        MotorFile {
            name: motor.name().to_string(),
            geometry,
            resistance_ohm: motor.resistance_ohm(),
            magnetics: MagneticsFile::Separable {
                iron: IronFile::Polynomial(m.iron().coeffs().to_vec()),
                airgap: AirgapFile::Fourier { r0: m.airgap().r0(), cos: m.airgap().cos().to_vec() },
            },
            flux_limit_wb: motor.flux_limit_wb(),
            current_limit_a: motor.explicit_current_limit_a(),
            iron_loss: motor.iron_loss(),
            mechanics: match motor.geometry().kind() {
                MotionKind::Rotating => {
                    MechanicsFile::Rotor { inertia_kg_m2: mech.inertia, damping_nm_s_per_rad: mech.damping }
                }
                MotionKind::Linear => MechanicsFile::Mover { mass_kg: mech.inertia, damping_n_s_per_m: mech.damping },
            },
        }
    }

    /// Pretty RON text of this file.
    pub fn to_ron(&self) -> String {
        let cfg = ron::ser::PrettyConfig::new().struct_names(true);
        ron::ser::to_string_pretty(self, cfg).unwrap_or_else(|e| format!("// could not serialize: {e}"))
    }
}

/// Turn a RON error into [`CoreError::Parse`] with its line and column.
pub fn ron_error(e: &ron::error::SpannedError) -> CoreError {
    CoreError::Parse { line: e.span.start.line, column: e.span.start.col, message: e.code.to_string() }
}

/// Parse the text of a motor file into its serde type (syntax and shape only).
pub fn parse_motor_file(text: &str) -> Result<MotorFile> {
    ron::from_str(text).map_err(|e| ron_error(&e))
}

/// Parse and validate the text of a motor file.
pub fn parse_motor(text: &str) -> Result<Motor<Magnetics>> {
    parse_motor_file(text)?.into_motor()
}
