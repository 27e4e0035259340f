// The FMU's variables: one list shared by the library (crates/vr-fmu) and `vrd fmu`, which includes
// this file to write the model description (plain consts, no dependencies). The value references are
// the order of the fields of `VrFmu` (time is 0); `tests::value_references_match` checks the two agree.

/// The model identifier: the library's file name without `lib` and `.so`.
pub const MODEL_IDENTIFIER: &str = "vr_fmu";
/// The instantiation token `fmi-export` derives from the model's name (checked by a test).
pub const INSTANTIATION_TOKEN: &str = "c3fc9d29-7b5a-5886-9a15-943ad86ec9aa";
/// The most phases an FMU has (variables `flux_0..flux_7` etc. exist for every phase up to this).
pub const MAX_PHASES: usize = 8;
/// The resource file naming the kind (`drive` or `motor`) and the entry file.
pub const ENTRY_FILE: &str = "vr-fmu.txt";
/// The folder in `resources/` that holds the drive or motor file and the files it refers to.
pub const FILES_DIR: &str = "files";

/// Tunable parameter: bus voltage (V) of a drive.
pub const VR_BUS_VOLTAGE: u32 = 1;
/// Fixed parameter: position at the start (rad or m), set before the end of initialization.
pub const VR_INITIAL_POSITION: u32 = 2;
/// Parameter (Boolean, plant): `speed` is an input.
pub const VR_SPEED_INPUT: u32 = 3;
/// Tunable parameter (plant): the longest integration step (s).
pub const VR_MAX_STEP: u32 = 4;
/// Input: torque command (N·m or N).
pub const VR_TORQUE_COMMAND: u32 = 5;
/// Input: load torque (N·m or N).
pub const VR_LOAD_TORQUE: u32 = 6;
/// Input or output: speed (rad/s or m/s).
pub const VR_SPEED: u32 = 7;
/// Output: electromagnetic torque.
pub const VR_TORQUE: u32 = 8;
/// Output: position.
pub const VR_POSITION: u32 = 9;
/// Output: magnetic energy stored in the phases (J).
pub const VR_MAGNETIC_ENERGY: u32 = 10;
/// Output: phase `j`'s flux (Wb).
pub const fn vr_flux(j: usize) -> u32 {
    11 + j as u32
}
/// Output: phase `j`'s current (A).
pub const fn vr_current(j: usize) -> u32 {
    11 + (MAX_PHASES + j) as u32
}
/// Output (drive) or input (plant): phase `j`'s voltage (V).
pub const fn vr_voltage(j: usize) -> u32 {
    11 + (2 * MAX_PHASES + j) as u32
}
/// Tunable parameter (drive on a free load): the load's extra inertia (kg·m² or kg).
pub const VR_EXTRA_INERTIA: u32 = 11 + 3 * MAX_PHASES as u32;
/// The first and last value references of the outputs the host never sets (torque, position,
/// magnetic energy, fluxes, currents).
pub const VR_OUTPUTS: (u32, u32) = (VR_TORQUE, 11 + 2 * MAX_PHASES as u32 - 1);
